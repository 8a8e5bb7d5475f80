"""The paper's tethered setup: two Pololu Qik 2s9v1 dual motor controllers on one serial line.

Pololu protocol (Qik 2s9v1 user's guide, Pololu document 0J25): a first 0xAA lets the
controllers learn the baud rate; then each command is 0xAA, device id, command & 0x7F, data
bytes (0-127). 0x88/0x8A drive M0 forward/reverse and 0x8C/0x8E M1, speed 0-127 (0 stops);
0x82 reads the error byte; 0x84 sets a parameter (parameter, value, 0x55, 0x2A). Parameter 3 is
the serial timeout, 0.262 s * x * 2**y (x: low 4 bits, y: next 3): the controllers stop the motors
by themselves when the laptop goes quiet.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import serial

from .. import TensegrityError
from ..link.ports import open_failure
from . import check_speeds

BAUD_DETECT = 0xAA
CMD_FIRMWARE = 0x81
CMD_ERROR = 0x82
CMD_SET_PARAM = 0x84
FORWARD = (0x88, 0x8C)  # M0, M1
REVERSE = (0x8A, 0x8E)
PARAM_TIMEOUT = 3
ERROR_BITS = {
    3: "data overrun",
    4: "frame error",
    5: "CRC error",
    6: "format error",
    7: "serial timeout",
}


class QikError(TensegrityError):
    """The controllers did not answer, refused a parameter, or reported an error."""


@dataclass(frozen=True)
class QikMotor:
    device: int  # Qik device id (0-127)
    channel: int  # 0 (M0) or 1 (M1)
    sign: int = 1  # -1 if the motor is wired the other way round


@dataclass(frozen=True)
class QikConfig:
    port: str
    baud: int = 19200
    motors: tuple[QikMotor, ...] = field(
        default_factory=lambda: (QikMotor(0, 0), QikMotor(0, 1), QikMotor(1, 0))
    )
    timeout_s: float = 0.5
    kick_ms: int = 200
    #: the authors' spinup_motor: motors whose |speed| is above this (of 127) start at full speed
    kick_threshold: int = 12
    heartbeat_s: float = 0.1

    def __post_init__(self) -> None:
        if not 1200 <= self.baud <= 38400:
            raise ValueError(f"baud must be in 1200..38400 (the Qik's range), got {self.baud}")
        if len(self.motors) != 3:
            raise ValueError(f"motors must list 3 motors, got {len(self.motors)}")
        seen = set()
        for i, m in enumerate(self.motors):
            if not 0 <= m.device <= 127 or m.channel not in (0, 1) or m.sign not in (1, -1):
                raise ValueError(
                    f"motors[{i}]: device 0..127, channel 0 or 1, sign 1 or -1; got {m}"
                )
            if (m.device, m.channel) in seen:
                raise ValueError(
                    f"motors[{i}]: device {m.device} channel {m.channel} is used twice"
                )
            seen.add((m.device, m.channel))
        if not 0.262 <= self.timeout_s <= 0.262 * 15 * 128:
            raise ValueError(f"timeout_s must be in 0.262..503 s, got {self.timeout_s}")
        if (
            isinstance(self.kick_threshold, bool)
            or not isinstance(self.kick_threshold, int)
            or not 0 <= self.kick_threshold <= 127
        ):
            raise ValueError(
                f"kick_threshold must be an integer in 0..127 (of full speed 127), got "
                f"{self.kick_threshold!r}"
            )
        if not isinstance(self.kick_ms, int) or not 0 <= self.kick_ms <= 1000:
            raise ValueError(f"kick_ms must be an integer in 0..1000, got {self.kick_ms!r}")
        if not self.heartbeat_s < self.timeout_s:
            raise ValueError("heartbeat_s must be shorter than timeout_s")

    @property
    def devices(self) -> list[int]:
        return sorted({m.device for m in self.motors})


def timeout_parameter(seconds: float) -> int:
    """The parameter-3 value whose timeout 0.262 s * x * 2**y is the shortest >= seconds."""
    best = None
    for y in range(8):
        x = math.ceil(seconds / (0.262 * 2**y) - 1e-9)
        if 1 <= x <= 15:
            t = 0.262 * x * 2**y
            if best is None or t < best[0]:
                best = (t, (y << 4) | x)
    if best is None:
        raise ValueError(f"no Qik serial timeout for {seconds} s")
    return best[1]


def speed_byte(v: float) -> int:
    """The authors' mapping: v in [0, 1] to -127..127 (v * 254 - 127)."""
    return int(round(v * 254 - 127))


class QikRobot:
    def __init__(self, config: QikConfig, port: serial.SerialBase | None = None) -> None:
        self.config = config
        try:
            self.port = port or serial.serial_for_url(
                config.port, baudrate=config.baud, timeout=0.2
            )
        except (serial.SerialException, ValueError) as e:
            raise QikError(open_failure(config.port, e)) from None
        self.speeds = [0, 0, 0]
        self._last_sent = 0.0
        self.port.write(bytes([BAUD_DETECT]))
        value = timeout_parameter(config.timeout_s)
        for device in config.devices:
            self._send(device, CMD_SET_PARAM, PARAM_TIMEOUT, value, 0x55, 0x2A)
            answer = self.port.read(1)
            if len(answer) != 1:
                raise QikError(f"Qik device {device} did not answer on {config.port}")
            if answer[0] != 0:
                raise QikError(f"Qik device {device} refused the serial timeout ({answer[0]})")
        self.stop()

    def _send(self, device: int, command: int, *data: int) -> None:
        if any(not 0 <= d <= 127 for d in data):
            raise QikError(f"Qik data bytes are 0..127, got {data}")
        self.port.write(bytes([0xAA, device, command & 0x7F, *data]))

    def _drive(self, i: int, s: int) -> None:
        m = self.config.motors[i]
        s *= m.sign
        if s >= 0:
            self._send(m.device, FORWARD[m.channel], s)
        else:
            self._send(m.device, REVERSE[m.channel], -s)

    def set_speeds(self, x: np.ndarray | list[float]) -> None:
        """Speeds on the paper's scale, with the authors' kick-start: every motor whose |speed|
        is above kick_threshold (12 of 127) first runs at full speed in its direction, then,
        after kick_ms (200), all three get their targets."""
        target = [speed_byte(v) for v in check_speeds(x)]
        kick = [abs(s) > self.config.kick_threshold for s in target]
        if self.config.kick_ms > 0 and any(kick):
            kicked = [
                (127 if s > 0 else -127) if k else s for s, k in zip(target, kick, strict=True)
            ]
            for i, s in enumerate(kicked):
                self._drive(i, s)
            self.speeds = kicked  # what hold() resends within the controllers' timeout
            self._last_sent = time.monotonic()
            self.hold(self.config.kick_ms / 1000)
        for i, s in enumerate(target):
            self._drive(i, s)
        self.speeds = target
        self._last_sent = time.monotonic()

    def hold(self, seconds: float) -> None:
        """Keep the speeds, resending them within the controllers' serial timeout."""
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            if now - self._last_sent >= self.config.heartbeat_s:
                for i, s in enumerate(self.speeds):
                    self._drive(i, s)
                self._last_sent = now
            time.sleep(min(0.01, max(0.0, end - now)))

    def errors(self) -> dict[int, list[str]]:
        """Each controller's error byte, decoded (read after every trial)."""
        out: dict[int, list[str]] = {}
        for device in self.config.devices:
            self.port.reset_input_buffer()
            self._send(device, CMD_ERROR)
            b = self.port.read(1)
            if len(b) != 1:
                raise QikError(f"Qik device {device} did not answer the error-byte request")
            out[device] = [text for bit, text in ERROR_BITS.items() if b[0] & (1 << bit)]
        return out

    def stop(self) -> None:
        for i in range(3):
            self._drive(i, 0)
        self.speeds = [0, 0, 0]

    def close(self) -> None:
        try:
            if self.port.is_open:
                self.stop()
        finally:
            self.port.close()


# setting up the controllers: which ids answer, and giving a new one its id


def _open(port: str, baud: int) -> serial.SerialBase:
    try:
        ser = serial.serial_for_url(port, baudrate=baud, timeout=0.05)
    except (serial.SerialException, ValueError) as e:
        raise QikError(open_failure(port, e)) from None
    ser.write(bytes([BAUD_DETECT]))  # the controllers learn the baud rate from it
    time.sleep(0.01)
    return ser


def scan(port: str, baud: int = 19200, ids: range = range(128)) -> dict[int, str]:
    """The device ids that answer on the line, with their firmware version (Pololu protocol:
    0xAA, id, 0x01 returns one ASCII byte)."""
    found: dict[int, str] = {}
    ser = _open(port, baud)
    try:
        for device in ids:
            ser.reset_input_buffer()
            ser.write(bytes([0xAA, device, CMD_FIRMWARE & 0x7F]))
            b = ser.read(1)
            if len(b) == 1:
                found[device] = chr(b[0]) if 32 <= b[0] < 127 else f"0x{b[0]:02x}"
    finally:
        ser.close()
    return found


def set_device_id(
    port: str,
    new_id: int,
    old_id: int | None = None,
    baud: int = 19200,
    power_cycle=None,
) -> None:
    """Give a controller device id `new_id` (parameter 0, kept in its non-volatile memory).

    With `old_id` the Pololu protocol addresses that controller alone; without it the compact
    protocol is used, which every controller on the line obeys: have only one connected then
    (the user's guide says so). A new 2s9v1 answers to id 9. If the new id is not answered at
    once, `power_cycle()` is called (ask the operator to switch the controller off and on) and
    the id is checked again.
    """
    if not 0 <= new_id <= 127:
        raise QikError(f"a Qik device id is 0..127, got {new_id}")
    if old_id is not None and not 0 <= old_id <= 127:
        raise QikError(f"a Qik device id is 0..127, got {old_id}")
    ser = _open(port, baud)
    try:
        ser.reset_input_buffer()
        body = [CMD_SET_PARAM, 0, new_id, 0x55, 0x2A]
        if old_id is None:
            ser.write(bytes(body))
        else:
            ser.write(bytes([0xAA, old_id, body[0] & 0x7F, *body[1:]]))
        answer = ser.read(1)
        if len(answer) != 1:
            who = "no controller" if old_id is None else f"no controller with id {old_id}"
            raise QikError(f"{who} answered on {port} at {baud} baud (a new 2s9v1 has id 9)")
        if answer[0] != 0:
            raise QikError(f"the controller refused device id {new_id} (answer {answer[0]})")
    finally:
        ser.close()
    if new_id in scan(port, baud, range(new_id, new_id + 1)):
        return
    if power_cycle is None:
        raise QikError(f"id {new_id} is stored but not answered yet: power-cycle the controller")
    power_cycle()
    if new_id not in scan(port, baud, range(new_id, new_id + 1)):
        raise QikError(f"after the power cycle no controller answers to id {new_id}")
