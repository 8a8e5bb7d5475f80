"""Reaching a board's REPL: the port opened exclusively, the firmware asked into maintenance
mode (or the REPL interrupted), mpremote, and the .mpy checks at the prompt."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable

from ..link.ports import open_failure
from .files import BAUD, MARCH, MPY_ARCH, FlashError, mpy_cross_version

#: the firmware's note of why it was reset (strut/startup.py RESET_NOTE): a reset asked for
RESET_NOTE = "f=open('reset.why','w')\nf.write('{why}')\nf.close()\n"


def _lock_holder(device: str) -> str:
    """Who holds the flock on a device (from /proc/locks), for the busy message."""
    try:
        st = os.stat(device)
        key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks") as f:
            for line in f:
                fields = line.split()
                if len(fields) > 5 and fields[1] == "FLOCK" and fields[5] == key:
                    pid = int(fields[4])
                    with open(f"/proc/{pid}/cmdline", "rb") as c:
                        cmd = c.read().replace(b"\0", b" ").decode(errors="replace").strip()
                    return f"pid {pid}: {cmd[:80]}"
    except (OSError, ValueError, IndexError):
        pass
    return "another program"


def open_port(port: str, timeout_s: float = 0.05):
    """The port opened exclusively, or a FlashError that says why not (missing, busy)."""
    import serial

    try:
        return serial.serial_for_url(port, baudrate=BAUD, timeout=timeout_s, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as e:
        text = str(e)
        if "exclusively lock" in text or "Resource temporarily unavailable" in text:
            raise FlashError(
                f"{port} is in use by {_lock_holder(port)}; stop it first (a board has one "
                "host at a time)"
            ) from None
        raise FlashError(open_failure(port, e)) from None


def _read_for(ser, seconds: float, until: Callable[[bytes], bool] | None = None) -> bytes:
    data = b""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        chunk = ser.read(4096)
        if chunk:
            data += chunk
            if until is not None and until(data):
                break
    return data


class Repl:
    """MicroPython's raw REPL over an open port (what mpremote speaks), for short commands."""

    def __init__(self, ser) -> None:
        self.ser = ser

    def enter(self, seconds: float = 3.0, tries: int = 2) -> bool:
        """Interrupt whatever runs and enter the raw REPL; False if no REPL answers.

        Bytes sent earlier (a protocol probe a program did not read) may still wait in the
        board's input and reach the REPL first: each try lets them drain, and the raw REPL is
        trusted only once it runs a command."""
        for _ in range(tries):
            self.ser.write(b"\r\x03\x03")
            _read_for(self.ser, 0.3)
            self.ser.write(b"\r\x02")  # the friendly REPL, whatever mode the junk left it in
            _read_for(self.ser, 0.3)
            self.ser.reset_input_buffer()
            self.ser.write(b"\r\x01")
            data = _read_for(self.ser, seconds / tries, lambda d: d.endswith(b"to exit\r\n>"))
            if not data.endswith(b"to exit\r\n>"):
                continue
            try:
                if self.exec("print(1)", 2.0).strip() == "1":
                    return True
            except FlashError:
                continue
        return False

    def exec(self, code: str, seconds: float = 5.0, wait: bool = True) -> str:
        self.ser.write(code.encode() + b"\x04")
        if not wait:
            return ""
        data = _read_for(self.ser, seconds, lambda d: d.count(b"\x04") >= 2)
        if not data.startswith(b"OK") or data.count(b"\x04") < 2:
            raise FlashError(f"the board's REPL did not run a command: {data[:80]!r}")
        out, err = data[2:].split(b"\x04")[:2]
        if err.strip():
            raise FlashError(f"the board said: {err.decode(errors='replace').strip()}")
        return out.decode(errors="replace")


def _ask_firmware_for_maintenance(ser, log: Callable[[str], None]) -> dict | None:
    """If this firmware runs there: its info, after it agreed to go into maintenance mode. A
    board with a key is asked with signed commands, if this laptop holds its key."""
    from ..link import keys
    from ..link.codec import Signer, StreamDecoder, encode

    dec = StreamDecoder()
    ser.reset_input_buffer()
    ser.write(b"\x00" + encode("get_info", 0))
    msgs = dec.feed(_read_for(ser, 0.6, lambda d: d.count(b"\x00") >= 3 and len(d) > 30))
    msgs += dec.feed(_read_for(ser, 0.1))
    info = next((m.fields() for m in msgs if m.name == "info"), None)
    if info is None:
        return None
    log(
        f"the board runs the firmware ({info['board']!r}, firmware {info['fw_major']}."
        f"{info['fw_minor']}.{info['fw_patch']}): asking it into maintenance mode"
    )
    signer = None
    identity = next((m.fields() for m in msgs if m.name == "identity"), None)
    if identity is not None and identity["signing"]:
        try:
            key = keys.load_key(int(info["board_id"]))
        except keys.KeyFileError as e:
            log(f"  {e}")
            key = None
        if key is None:
            log("  it takes signed commands only, and this laptop has no key for it: by REPL")
            return None
        signer = Signer(key)
        signer.raise_to(int(identity["counter_floor"]))
        ser.write(encode("get_info", 0, signer=signer))
        _read_for(ser, 0.3)
    ser.write(encode("maintenance", 1, signer=signer))
    answers = [m for m in dec.feed(_read_for(ser, 0.6)) if m.name in ("ack", "nack")]
    if not any(m.name == "ack" and m.raw[0] == 1 for m in answers):
        why = "older firmware" if signer is None else "the key held here is not its key"
        log(f"  it did not agree to maintenance mode ({why}): through its REPL instead")
        return None
    return info


def _reopen(port: str, seconds: float = 10.0):
    """The port again after a reset (a native-USB board re-enumerates)."""
    end = time.monotonic() + seconds
    last: Exception | None = None
    while time.monotonic() < end:
        try:
            return open_port(port)
        except FlashError as e:
            last = e
            time.sleep(0.2)
    raise FlashError(f"the board did not come back after its reset: {last}")


def enter_maintenance(port: str, log: Callable[[str], None] = lambda s: None, seconds=10.0):
    """An open port to the board's raw REPL, the board in maintenance mode."""
    ser = open_port(port)
    try:
        asked = _ask_firmware_for_maintenance(ser, log)
        repl = Repl(ser)
        if asked is None:
            if not repl.enter():
                raise FlashError(
                    f"no MicroPython at {port}: neither the firmware's protocol nor a REPL "
                    "answered (wrong port, or a board without MicroPython: see docs/hardware.md "
                    "for installing it)"
                )
            log("at the board's REPL: resetting it into maintenance mode")
            repl.exec(
                "f=open('maintenance','w')\nf.write('tensegrity flash\\n')\nf.close()\n"
                + RESET_NOTE.format(why="maintenance")
                + "import machine\nmachine.reset()",
                wait=False,
            )
        ser.close()
    except BaseException:
        ser.close()
        raise
    time.sleep(0.3)
    ser = _reopen(port, seconds)
    repl = Repl(ser)
    deadline = time.monotonic() + seconds
    while True:
        data = _read_for(ser, 0.5)
        if repl.enter(2.0):
            break
        if time.monotonic() > deadline:
            ser.close()
            raise FlashError(f"the board did not come back to its REPL after its reset: {data!r}")
    check = repl.exec(
        "import os\ntry:\n print(os.stat('maintenance')[6])\nexcept OSError:\n print('none')"
    )
    if "none" in check:
        ser.close()
        raise FlashError("the board came back, but not in maintenance mode")
    return ser, repl


def leave_maintenance(repl: Repl) -> None:
    """Out of maintenance mode again, the board left as it was found: its firmware runs after
    the reset (which the note tells it was asked for: no fault to the next host)."""
    repl.exec(
        "import os\ntry:\n os.remove('maintenance')\nexcept OSError:\n pass\n"
        + RESET_NOTE.format(why="maintenance")
        + "import machine\nmachine.reset()",
        wait=False,
    )


def mpremote(port: str, args: list[str], timeout_s: float) -> str:
    cmd = [sys.executable, "-m", "mpremote", "connect", port, "resume", *args]
    try:
        p = subprocess.run(cmd, capture_output=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as e:
        raise FlashError(f"mpremote did not finish within {timeout_s:.0f} s") from e
    out = p.stdout.decode("utf-8", "replace")  # a board may print anything, frames included
    if p.returncode != 0:
        err = (p.stderr or p.stdout).decode("utf-8", "replace").strip()
        raise FlashError(f"mpremote failed ({p.returncode}): {err[-300:]}")
    return out


def check_mpy(repl: Repl, mcu: str) -> None:
    answer = repl.exec("import sys\nprint(getattr(sys.implementation, '_mpy', 0))").strip()
    try:
        value = int(answer)
    except ValueError:
        raise FlashError(f"the board did not say its .mpy version: {answer!r}") from None
    version, sub, arch = value & 0xFF, (value >> 8) & 3, value >> 10
    want_version, want_sub = mpy_cross_version()
    if version != want_version or sub < want_sub:
        raise FlashError(
            f"the board's MicroPython reads .mpy v{version}.{sub}, but mpy-cross makes "
            f"v{want_version}.{want_sub}: update MicroPython on the board (1.23 or newer), or "
            "flash without --mpy"
        )
    march = MARCH[mcu]
    if arch not in (0, MPY_ARCH[march]):
        raise FlashError(
            f"the board's MicroPython runs native code for architecture {arch}, not {march} "
            f"(profile {mcu}): is --board right?"
        )
