"""A simulated pair of Qik 2s9v1 controllers behind a real pseudo-terminal.

It parses the Pololu protocol as the user's guide documents it (a 0xAA baud-detect byte first,
then 0xAA, device id, command, data), refuses malformed bytes by setting the format-error bit, and
answers the error-byte and set-parameter commands.
"""

from __future__ import annotations

import os
import pty
import select
import threading
import tty

DATA_LENGTH = {
    0x08: 1,
    0x0A: 1,
    0x0C: 1,
    0x0E: 1,
    0x09: 1,
    0x0B: 1,
    0x0D: 1,
    0x0F: 1,
    0x06: 0,
    0x07: 0,
    0x01: 0,
    0x02: 0,
    0x03: 1,
    0x04: 4,
}
FORMAT_ERROR = 1 << 6


class FakeQik:
    def __init__(self, devices=(0, 1)) -> None:
        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        self.device_path = os.ttyname(self.slave)
        self.devices = {d: {"m0": 0, "m1": 0, "params": {}, "error": 0} for d in devices}
        self.wire = bytearray()  # every byte received, in order
        self.packets: list[bytes] = []  # every well-formed packet
        self.baud_detected = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        os.close(self.master)
        os.close(self.slave)

    def _timeout_s(self, state) -> float | None:
        v = state["params"].get(3, 0)
        return 0.262 * (v & 0x0F) * 2 ** (v >> 4) if v else None

    def _check_timeouts(self) -> None:
        """The controllers' serial timeout: no command for that long stops the motors."""
        import time

        for state in self.devices.values():
            t = self._timeout_s(state)
            if t and time.monotonic() - state.get("last", time.monotonic()) > t:
                if state["m0"] or state["m1"]:
                    state["m0"] = state["m1"] = 0
                    state["error"] |= 1 << 7

    def _bytes(self):
        while not self._stop:
            self._check_timeouts()
            ready, _, _ = select.select([self.master], [], [], 0.02)
            if ready:
                for b in os.read(self.master, 1024):
                    self.wire.append(b)
                    yield b

    def _run(self) -> None:
        stream = self._bytes()
        for b in stream:
            if not self.baud_detected:
                self.baud_detected = b == 0xAA
                continue
            if b != 0xAA:
                self._format_error_all()
                continue
            try:
                device = next(stream)
                cmd = next(stream)
                if device > 127 or cmd not in DATA_LENGTH:
                    self._format_error_all()
                    continue
                data = bytes(next(stream) for _ in range(DATA_LENGTH[cmd]))
            except StopIteration:
                return
            if device not in self.devices:
                continue
            state = self.devices[device]
            if any(d > 127 for d in data):
                state["error"] |= FORMAT_ERROR
                continue
            self.packets.append(bytes([0xAA, device, cmd, *data]))
            import time

            state["last"] = time.monotonic()
            self._apply(state, cmd, data)

    def _format_error_all(self) -> None:
        for state in self.devices.values():
            state["error"] |= FORMAT_ERROR

    def _apply(self, state, cmd, data) -> None:
        if cmd in (0x08, 0x0A, 0x0C, 0x0E):
            channel = "m0" if cmd < 0x0C else "m1"
            state[channel] = data[0] if cmd in (0x08, 0x0C) else -data[0]
        elif cmd in (0x06, 0x07):
            state["m0" if cmd == 0x06 else "m1"] = 0
        elif cmd == 0x02:
            os.write(self.master, bytes([state["error"]]))
            state["error"] = 0
        elif cmd == 0x04:
            param, value, k1, k2 = data
            if (k1, k2) != (0x55, 0x2A) or param > 3:
                os.write(self.master, b"\x01")
            else:
                state["params"][param] = value
                os.write(self.master, b"\x00")
