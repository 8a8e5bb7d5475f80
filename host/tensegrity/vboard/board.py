"""VirtualBoard: the firmware in the MicroPython unix port, as strict as a board (see the
package's docstring): power-on and resets, the watchdog, pins and PWM, ADC, I2C, and the USB
serial (a pseudo-terminal) or a TCP link. One idea: the board's life cycle and its links share
its state and its lock, and it reads better whole."""

from __future__ import annotations

import errno
import os
import pty
import select
import signal
import socket
import subprocess
import tempfile
import threading
import time
import tty
from pathlib import Path
from typing import Any

from .files import micropython_command, virtual_hardware_dir
from .hardware import (
    CAUSES,
    HARD,
    PWRON,
    SOFT,
    WDT,
    BoardProfile,
    Event,
    Mpu6050,
    PinState,
    VirtualBoardError,
)


class VirtualBoard:
    """The firmware in a MicroPython interpreter, its hardware world and its USB serial.

    `device` is the serial port to open (pyserial, mpremote). Start with `start()` (a thread
    serves the board) and end with `close()`; or `serve()` in the foreground.
    """

    #: bytes the USB serial holds for a host that is not reading (TinyUSB's CDC FIFO and the
    #: pseudo-terminal's own buffer beyond it); then the board's writes block
    USB_BUFFER = 4096
    #: bytes from the host the board holds before its USB stops taking more (TinyUSB's CDC
    #: receive FIFO and MicroPython's stdin ring buffer); then the host's writes wait
    USB_RX_BUFFER = 1024

    def __init__(
        self,
        root: str | Path,
        board: str | None = None,
        battery_v: float = 3.9,
        uid: bytes = b"\x00\x00\x00\x00\x00\x00\x00\x2a",
        imu: Mpu6050 | None = None,
        heap: str | None = None,
        interpreter: str | None = None,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise VirtualBoardError(f"the board filesystem {self.root} is not a directory")
        self.profile = BoardProfile.load(board or self._configured_board())
        self.battery_v = battery_v
        self.analog: dict[int, float] = {}
        self.uid = uid
        self.imu = imu if imu is not None else Mpu6050()
        self.i2c_devices: dict[int, Any] = {Mpu6050.ADDRESS: self.imu}
        #: a bus held low (a chip latched up mid-transfer, a crushed wire): every transfer
        #: waits out the timeout the firmware gave its I2C (the ports' default: 50 ms) and
        #: fails with ETIMEDOUT, the CPU blocked in it meanwhile
        self.i2c_stuck = False
        self._later: list[tuple[float, socket.socket, str]] = []  # answers not due yet
        self.heap = heap
        #: the MicroPython unix port to run (a 32-bit build, say); default: this environment's
        self.interpreter = interpreter
        self.events: list[Event] = []
        self.console = bytearray()  # what the interpreter printed, last 64 KB
        self.resets: list[tuple[float, int]] = []
        self.proc: subprocess.Popen | None = None
        self.lock = threading.RLock()
        self._t0 = time.monotonic()
        self._pins: dict[int, PinState] = {}
        self._wdt_timeout_s: float | None = None
        self._wdt_fed = 0.0
        self._raw_repl = False
        self._running = False  # the interpreter has started MicroPython code (said hello)
        self._pending_reset: int | None = None
        self._cause = PWRON
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tmp = tempfile.TemporaryDirectory(prefix="vboard-")
        self._world_path = str(Path(self._tmp.name) / "world.sock")
        self._server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._server.bind(self._world_path)
        self._server.listen(4)
        self._server.setblocking(False)
        self._conns: dict[socket.socket, bytearray] = {}
        self.master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        # what the board sent that the host has not read yet: past USB_BUFFER the board's
        # writes block, as a USB CDC device's do when its host stops reading
        self._to_host_pending = bytearray()
        self.device = os.ttyname(self._slave)
        self._child = -1
        # what the host sent that the interpreter has not read yet: past USB_RX_BUFFER the
        # world stops reading the host's side, so the host's writes wait (a USB CDC device
        # NAKs its host), and the world never blocks on the interpreter, which may be waiting
        # on the world itself (an I2C transfer)
        self._to_child = bytearray()

    def _configured_board(self) -> str:
        import json

        for path in (self.root / "strut" / "config.json", self.root / "config.json"):
            if path.exists():
                try:
                    return str(json.loads(path.read_text()).get("board", "tinypico"))
                except ValueError:
                    break
        return "tinypico"

    # time and records
    def now(self) -> float:
        return time.monotonic() - self._t0

    def _record(self, kind: str, pin: int = -1, value: float = 0.0, extra: str = "") -> None:
        self.events.append(Event(self.now(), kind, pin, value, extra, tuple(self.energised())))

    def energised_events(self, since_s: float = 0.0) -> list[Event]:
        """The recorded moments, from `since_s` on, after which some motor was energised."""
        return [e for e in self.events if e.t_s >= since_s and any(e.energised)]

    # the hardware the world can see
    def pin_level(self, pin: int) -> int:
        """The level on a pin now: a PWM's (high while its duty > 0), an output's, or the pull
        of its reset state (0 when it floats: the drivers pull their inputs down)."""
        s = self._pins.get(pin)
        if s is None:
            return self.profile.reset_levels.get(pin, 0)
        if s.pwm_duty is not None:
            return 1 if s.pwm_duty > 0 else 0
        if s.output:
            return s.value
        return self.profile.reset_levels.get(pin, 0)

    def energised(self) -> list[bool]:
        """Whether each motor's driver drives it now."""
        out = []
        for a, b in self.profile.motor_pins:
            if self.profile.driver == "drv8876":
                out.append(self.pin_level(b) == 1)  # (phase, enable)
            else:
                out.append(self.pin_level(a) != self.pin_level(b))  # (in1, in2)
        return out

    def motor_drive(self) -> list[float]:
        """Each motor's drive now in [-1, 1] (duty over full scale, signed by direction)."""
        out = []
        for a, b in self.profile.motor_pins:
            if self.profile.driver == "drv8876":
                en = self._pins.get(b)
                duty = (
                    en.pwm_duty if en and en.pwm_duty is not None else 65535 * self.pin_level(b)
                ) / 65535
                out.append(duty if self.pin_level(a) else -duty)
            else:
                da = self._duty_of(a)
                db = self._duty_of(b)
                out.append((da - db) / 65535)
        return out

    def _duty_of(self, pin: int) -> int:
        s = self._pins.get(pin)
        if s is not None and s.pwm_duty is not None:
            return s.pwm_duty
        return 65535 * self.pin_level(pin)

    def set_battery(self, volts: float) -> None:
        self.battery_v = float(volts)

    def pin_voltage(self, pin: int) -> float:
        if pin in self.analog:
            return self.analog[pin]
        if pin == self.profile.battery_adc:
            return self.battery_v / self.profile.battery_divider
        return 0.0

    # power
    def start(self) -> VirtualBoard:
        self._power_on(PWRON)
        self._thread = threading.Thread(target=self._loop, name="vboard", daemon=True)
        self._thread.start()
        return self

    def serve(self) -> None:
        self._power_on(PWRON)
        self._loop()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._kill()
        for c in list(self._conns):
            c.close()
        self._server.close()
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._tmp.cleanup()

    def __enter__(self) -> VirtualBoard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def power_cycle(self) -> None:
        """Unplug and plug in again."""
        with self.lock:
            self._pending_reset = PWRON

    def machine_reset(self) -> None:
        """What `mpremote reset` does (machine.reset() at the REPL): a reset with the cause the
        port gives it, HARD, or WDT on the rp2 (ports/rp2/modmachine.c), and no note."""
        with self.lock:
            self._pending_reset = WDT if self.profile.mcu == "rp2" else HARD

    def hang(self) -> None:
        """Stop the firmware dead (SIGSTOP), as a lock-up would: only the watchdog helps now."""
        if self.proc is not None:
            self.proc.send_signal(signal.SIGSTOP)

    def _kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGCONT)
            except ProcessLookupError:
                pass
            self.proc.kill()
            self.proc.wait()
        if self._child >= 0:
            try:
                os.close(self._child)
            except OSError:
                pass
            self._child = -1
        self._to_child.clear()  # what the old interpreter had not read is gone with it
        for c in list(self._conns):
            c.close()
            del self._conns[c]

    def _power_on(self, cause: int) -> None:
        """Start the interpreter: every pin back in its reset state (a hard reset or power-on)
        or as it was (a soft reset: the chip kept running)."""
        hard = cause != SOFT
        self._kill()
        self._running = False
        if hard:
            self._pins.clear()
            self._wdt_timeout_s = None
            self.imu.power_on()
            self._raw_repl = False
        self._cause = cause if (hard or self.profile.mcu.startswith("esp32")) else self._cause
        self.resets.append((self.now(), cause))
        self._record("power-on", value=cause, extra=CAUSES.get(cause, str(cause)))
        m, s = pty.openpty()
        tty.setraw(s)
        env = {
            **os.environ,
            "MICROPYPATH": f".frozen:{virtual_hardware_dir()}",
            "VBOARD_WORLD": self._world_path,
            "VBOARD_MCU": self.profile.mcu,
            "VBOARD_RESET_CAUSE": str(self._cause),
            "VBOARD_UID": self.uid.hex(),
            "VBOARD_RUN_MAIN": "0" if self._raw_repl else "1",
        }
        cmd = [self.interpreter or micropython_command()]
        if self.heap:
            cmd += ["-X", f"heapsize={self.heap}"]
        cmd += ["-i", str(virtual_hardware_dir() / "_boot.py")]
        self.proc = subprocess.Popen(cmd, stdin=s, stdout=s, stderr=s, cwd=self.root, env=env)
        os.close(s)
        os.set_blocking(m, False)
        self._child = m
        if not hard:
            os.write(self.master, b"MPY: soft reboot\r\n")
            if self._raw_repl:
                self._write_child(b"\x01")

    # the loop: world socket, serial relay, watchdog
    def _loop(self) -> None:
        while not self._stop.is_set():
            fds = [self._server, *self._conns]
            if len(self._to_child) < self.USB_RX_BUFFER:
                fds.append(self.master)
            if self._child >= 0 and len(self._to_host_pending) < self.USB_BUFFER:
                fds.append(self._child)
            out = [self.master] if self._to_host_pending else []
            if self._to_child and self._child >= 0:
                out.append(self._child)
            try:
                wait = 0.01
                if self._later:
                    wait = max(0.0, min(wait, min(a[0] for a in self._later) - time.monotonic()))
                ready, writable, _ = select.select(fds, out, [], wait)
            except (OSError, ValueError):
                ready, writable = [], []
            with self.lock:
                if self.master in writable:
                    self._flush_to_host()
                if self._child in writable:
                    self._flush_to_child()
                for r in ready:
                    if r is self._server:
                        self._accept()
                    elif r == self.master:
                        self._from_host()
                    elif r == self._child:
                        self._from_interpreter()
                    elif r in self._conns:
                        self._from_hardware(r)
                self._answer_due()
                self._check_power()

    def _accept(self) -> None:
        try:
            conn, _ = self._server.accept()
        except OSError:
            return
        conn.setblocking(True)
        self._conns[conn] = bytearray()

    def _check_power(self) -> None:
        if self._pending_reset is not None:
            cause, self._pending_reset = self._pending_reset, None
            self._power_on(cause)
            return
        if self._wdt_timeout_s is not None and self.proc is not None:
            if time.monotonic() - self._wdt_fed > self._wdt_timeout_s:
                self._record("reset", extra="watchdog")
                self._power_on(WDT)
                return
        if self.proc is not None and self.proc.poll() is not None:
            self._drain_child()
            self._record("exit", value=self.proc.returncode)
            # the REPL ended (Ctrl-D) or the program called sys.exit(): a soft reset
            self._power_on(SOFT)

    def _drain_child(self) -> None:
        try:
            while self._child >= 0 and select.select([self._child], [], [], 0)[0]:
                data = os.read(self._child, 4096)
                if not data:
                    break
                self._to_host(data)
        except OSError:
            pass

    def _to_host(self, data: bytes) -> None:
        self.console += data
        del self.console[:-65536]
        self._to_host_pending += data
        self._flush_to_host()

    def _flush_to_host(self) -> None:
        try:
            n = os.write(self.master, self._to_host_pending)
        except BlockingIOError:
            return  # the host is not reading: the board's writes wait
        except OSError:
            n = len(self._to_host_pending)
        del self._to_host_pending[:n]

    def _from_interpreter(self) -> None:
        try:
            data = os.read(self._child, 4096)
        except OSError:
            data = b""
        if data:
            self._to_host(data)

    def _from_host(self) -> None:
        try:
            data = os.read(self.master, max(1, self.USB_RX_BUFFER - len(self._to_child)))
        except OSError:
            return
        out = bytearray()
        for b in data:
            if b == 0x01:
                self._raw_repl = True
            elif b == 0x02:
                self._raw_repl = False
            if b == 0x03 and self._running and not self._at_prompt() and self._interrupt_enabled():
                self._write_child(bytes(out))
                out.clear()
                self.proc.send_signal(signal.SIGINT)  # the REPL's receive interrupt
                continue
            out.append(b)
        self._write_child(bytes(out))

    def _write_child(self, data: bytes) -> None:
        if data and self._child >= 0:
            self._to_child += data
            self._flush_to_child()

    def _flush_to_child(self) -> None:
        if not self._to_child or self._child < 0:
            return
        try:
            n = os.write(self._child, self._to_child)
        except BlockingIOError:
            return  # the interpreter is not reading now: the rest waits, the world goes on
        except OSError:
            n = len(self._to_child)
        del self._to_child[:n]

    def _interrupt_enabled(self) -> bool:
        """Ctrl-C interrupts iff the firmware's interrupt character is 3: on the unix port,
        micropython.kbd_intr(3) installs a SIGINT handler and kbd_intr(-1) removes it. Before
        the interpreter runs MicroPython code (its host process starting) a byte is data, as
        bytes reaching a board during its ROM boot are."""
        if self.proc is None or self.proc.poll() is not None:
            return False
        try:
            with open(f"/proc/{self.proc.pid}/status") as f:
                for line in f:
                    if line.startswith("SigCgt:"):
                        return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
        except OSError:
            return False
        return False

    def _at_prompt(self) -> bool:
        """The REPL waits for a line (blocked reading stdin): there Ctrl-C is a character."""
        if self.proc is None:
            return False
        try:
            with open(f"/proc/{self.proc.pid}/syscall") as f:
                fields = f.read().split()
        except OSError:
            return False
        return len(fields) > 1 and fields[0] == "0" and int(fields[1], 16) == 0

    # the hardware layer's requests
    def _from_hardware(self, conn: socket.socket) -> None:
        try:
            data = conn.recv(65536)
        except OSError:
            data = b""
        if not data:
            conn.close()
            del self._conns[conn]
            return
        buf = self._conns[conn]
        buf += data
        while True:
            i = buf.find(b"\n")
            if i < 0:
                break
            line = bytes(buf[:i]).decode("ascii", "replace")
            del buf[: i + 1]
            words = line.split()
            if self.i2c_stuck and words and words[0] in ("I", "J"):
                # answered when the firmware's I2C timeout (its last word, us) has passed
                due = time.monotonic() + int(words[-1]) / 1e6
                self._later.append((due, conn, f"E {errno.ETIMEDOUT}"))
                continue
            answer = self._handle(words)
            if answer is not None:
                self._answer(conn, answer)

    def _answer(self, conn: socket.socket, answer: str) -> None:
        try:
            conn.sendall(answer.encode() + b"\n")
        except OSError:
            pass

    def _answer_due(self) -> None:
        now = time.monotonic()
        due = [a for a in self._later if a[0] <= now]
        if due:
            self._later = [a for a in self._later if a[0] > now]
            for _, conn, answer in due:
                if conn in self._conns:
                    self._answer(conn, answer)

    def _pin(self, pin: int) -> PinState:
        return self._pins.setdefault(pin, PinState())

    def _handle(self, words: list[str]) -> str | None:
        if not words:
            return None
        op, args = words[0], words[1:]
        if op == "P":  # Pin(id, mode, pull, value)
            pin = int(args[0])
            s = self._pin(pin)
            if args[3] != "-":
                s.value = int(args[3])
            if args[1] != "None":
                s.output = int(args[1]) in (3, 7)  # OUT, OPEN_DRAIN
            self._record("pin", pin, s.value, "out" if s.output else "in")
        elif op == "V":
            pin, v = int(args[0]), int(args[1])
            s = self._pin(pin)
            s.value = v
            self._record("pin", pin, v, "out" if s.output else "in")
        elif op == "W":  # PWM(pin, freq, duty)
            pin, duty = int(args[0]), int(args[2])
            self._pin(pin).pwm_duty = duty
            self._record("pwm", pin, duty, args[1])
        elif op == "D":
            pin, duty = int(args[0]), int(args[1])
            self._pin(pin).pwm_duty = duty
            self._record("duty", pin, duty)
        elif op == "F":
            self._record("freq", int(args[0]), float(args[1]))
        elif op == "T":
            self._wdt_timeout_s = int(args[0]) / 1000
            self._wdt_fed = time.monotonic()
            self._record("wdt", value=int(args[0]))
        elif op == "f":
            self._wdt_fed = time.monotonic()
        elif op == "R":
            self._record("reset", extra="machine.reset()")
            # the rp2 port resets through the watchdog (watchdog_reboot), and reset_cause() then
            # says WDT_RESET: it knows only power-on and watchdog (ports/rp2/modmachine.c)
            self._pending_reset = WDT if self.profile.mcu == "rp2" else HARD
        elif op == "A":
            return f"{self.pin_voltage(int(args[0])):.6f}"
        elif op == "I":
            addr, reg, n = (int(a) for a in args[:3])
            dev = self.i2c_devices.get(addr)
            if dev is None:
                return f"E {errno.ENODEV}"
            try:
                return dev.read(reg, n).hex()
            except OSError as e:  # the device NACKs or the transfer fails
                return f"E {e.errno or errno.EIO}"
        elif op == "J":
            addr, reg = int(args[0]), int(args[1])
            dev = self.i2c_devices.get(addr)
            if dev is None:
                return f"E {errno.ENODEV}"
            try:
                dev.write(reg, bytes.fromhex(args[2] if args[2] != "-" else ""))
            except OSError as e:
                return f"E {e.errno or errno.EIO}"
            return "ok"
        elif op == "K":
            return " ".join(str(a) for a in sorted(self.i2c_devices))
        elif op == "H":
            self._running = True  # MicroPython code runs: its Ctrl-C state is what SigCgt says
            self._record("hello", extra=" ".join(args))
        return None
