"""The strut board (this project's firmware), over any pyserial URL: /dev/ttyUSB0, COM3,
socket://host:port (Wi-Fi), rfc2217://... Commands are acked and retried (protocol/SPEC.md 4);
`hold` keeps the link alive with heartbeats while a gait runs. A board with a key takes signed
commands only (SPEC.md 7): its key is found on this laptop by the board's id."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import serial
from tensegrity_protocol import schema

from ..link import keys
from ..link.codec import SCHEMA_HASH, Message, Signer, StreamDecoder
from ..link.ports import open_failure
from ..link.session import (
    AuthRefused,
    CommandRefused,
    CommandSender,
    LinkError,
    LinkTimeout,
)
from . import check_speeds

HEARTBEAT_S = 0.1


def _with_the_boards_word(e: CommandRefused) -> None:
    """Add to a refused get_info what the board said with it (a log frame at error level or
    above: a key file cut short, a firmware that cannot start), so that the user reads why."""
    said = [m.tail for m in e.seen if m.name == "log" and m.raw[0] >= 3]
    if said:
        e.args = (f"{e.args[0]}; the board says: {said[-1]}",)


def imu_reading(telemetry: Message) -> bool:
    """Whether a telemetry frame carries an IMU sample: a board with none newer than its IMU's
    last failure sends ax..gz at raw -32768 (SPEC.md 5), never its last sample again."""
    return all(telemetry.raw[k] != schema.NO_READING for k in range(1, 7))


class ProtocolMismatch(LinkError):
    """The board speaks another protocol version, or its message table differs."""


class BoardSilent(LinkTimeout):
    """The board stopped answering (no ack after every retry), or its port broke."""


class AuthError(LinkError):
    """The board takes signed commands only, and this host cannot sign them as it wants."""


#: the longest command signed (set_speeds: 34 bytes on the wire) and its answer (ack: 13)
WIRE_BYTES = 47


class StrutRobot:
    def __init__(
        self,
        url: str,
        baudrate: int = 115200,
        ack_timeout_s: float = 0.1,
        retries: int = 3,
        ttl_ms: int = 0,
        key: bytes | None = None,
    ) -> None:
        """`ack_timeout_s` and `retries`: how long to wait for each ack and how often to send
        again (protocol/SPEC.md 4); a slow radio link, or a busy host, wants more."""
        """`key`: the board's signing key; None: the one this laptop holds for the board's id
        (link/keys.py), if the board asks for signed commands."""
        try:
            # exclusive: a second program on the same board is refused, not interleaved
            self.port = serial.serial_for_url(url, baudrate=baudrate, timeout=0.01, exclusive=True)
        except (serial.SerialException, ValueError) as e:
            raise LinkError(open_failure(url, e)) from None
        self.url = url
        self.decoder = StreamDecoder()
        if "://" not in url:
            # SPEC.md 4: the ack timeout includes both frames' time on a serial wire (the
            # longest command signed and its answer: 47 bytes of 10 bits)
            ack_timeout_s += WIRE_BYTES * 10 / baudrate
        self.sender = CommandSender(
            ack_timeout_s, retries, signer=None if key is None else Signer(key)
        )
        self.key_path: str | None = None if key is None else "(given)"
        #: the board's identity message (None: a protocol 1.0 board, which sends none)
        self.identity: dict[str, object] | None = None
        self.ttl_ms = ttl_ms
        self.telemetry: Message | None = None
        self.faults: list[Message] = []
        self.imu_faults = 0  # fault 3 frames (the IMU lost) since the session opened
        self.logs: list[Message] = []
        self.info: dict[str, object] | None = None
        #: messages received, by name (telemetry, ack, ...)
        self.message_counts: Counter[str] = Counter()
        #: the board's frames lost on the way, from the gaps in its seq (SPEC.md 4)
        self.lost_frames = 0
        self._board_seq: int | None = None
        self._last_sent = 0.0
        try:
            self.port.write(b"\x00")  # close any partial frame the board holds
            self.info = self._get_info()
        except BaseException:
            self.port.close()
            raise

    # plumbing
    def _pump(self) -> list[Message]:
        data = self.port.read(4096)
        msgs = self.decoder.feed(data) if data else []
        if any(m.spec.direction != "b2h" for m in msgs):
            # a command's id from the board: counted as unknown and ignored (SPEC.md 3)
            self.decoder.counters["unknown"] += sum(m.spec.direction != "b2h" for m in msgs)
            msgs = [m for m in msgs if m.spec.direction == "b2h"]
        for m in msgs:
            if self._board_seq is None or m.name == "info":
                self._board_seq = m.seq  # a session's info: the board's numbering from here
            else:
                d = (m.seq - self._board_seq) & 0xFF
                if 1 <= d <= 127:  # newer: the frames between were lost
                    self.lost_frames += d - 1
                    self._board_seq = m.seq
                # d = 0 (a duplicate) or >= 128 (older): handled, and no loss
            self.message_counts[m.name] += 1
            if m.name == "telemetry":
                self.telemetry = m
            elif m.name == "fault":
                self.faults.append(m)
                if m.raw[0] == schema.FAULT_IMU:
                    self.imu_faults += 1
            elif m.name == "log":
                self.logs.append(m)
        return msgs

    def command(
        self, name: str, answer_within_s: float | None = None, **fields: object
    ) -> list[Message]:
        """Send one command and wait for its ack; the messages seen meanwhile are returned."""
        now = time.monotonic()
        frame = self.sender.send(name, now, answer_within_s, **fields)
        seen: list[Message] = []
        try:
            self.port.write(frame)
            self._last_sent = now
            while True:
                for m in self._pump():
                    seen.append(m)
                    try:
                        if self.sender.on_message(m) == "acked":
                            return seen
                    except CommandRefused as e:
                        e.seen = seen  # what came with the refusal (a refused get_info: info)
                        raise
                again = self.sender.poll(time.monotonic())  # LinkTimeout after the last retry
                if again is not None:
                    self.port.write(again)
        except LinkTimeout as e:
            raise BoardSilent(f"the board at {self.url} stopped answering: {e}") from e
        except (serial.SerialException, OSError) as e:
            raise BoardSilent(
                f"the board at {self.url} stopped answering: its link broke during {name} ({e})"
            ) from e
        finally:
            # cut short (a broken port, Ctrl-C): the next command, stop() on the way out
            # among them, is sent, not refused as overlapping this one
            self.sender.abandon()

    def _get_info(self, tries: int = 3) -> dict[str, object]:
        """Open a session: get_info, answered by info and identity, then ack. A board with a
        key answers an unsigned get_info with info and identity and nack 9: the host then
        looks up the key for that board id and asks again, signed."""
        infos: list[Message] = []
        auth_tries = timeouts = 0
        for _ in range(2 * tries + 2):
            try:
                seen = self.command("get_info")
            except BoardSilent as e:
                # get_info is idempotent: on a noisy radio link its long answer (info and
                # identity) can be lost several times over, so a session is worth a few rounds
                timeouts += 1
                if timeouts >= tries:
                    raise BoardSilent(
                        f"no answer from a strut board at {self.url}: {e.__cause__ or e}"
                    ) from e
                continue
            except AuthRefused as e:
                auth_tries += 1
                self._check_identity(e.seen)
                if auth_tries > 2 or not self._learn_signer(e.seen):
                    _with_the_boards_word(e)
                    raise
                continue
            except CommandRefused as e:  # a board that cannot start: nack 8, and why
                _with_the_boards_word(e)
                raise
            infos = [m for m in seen if m.name == "info"]
            if infos:
                self._check_identity(seen)
                break  # else the info frame was lost on the way and the ack was not: again
        if not infos:
            raise LinkError(f"the board at {self.url} acked get_info without an info message")
        info = infos[-1].fields()
        if self.identity is not None and self.identity["signing"] and self.sender.signer is None:
            raise AuthError(f"the board at {self.url} says it signs, yet took an unsigned command")
        info["signing"] = None if self.identity is None else bool(self.identity["signing"])
        return info

    def _check_identity(self, seen: list[Message]) -> None:
        infos = [m for m in seen if m.name == "info"]
        if infos and infos[-1].raw[0] != schema.VERSION:
            raise ProtocolMismatch(
                f"protocol version mismatch: the board at {self.url} speaks version "
                f"{infos[-1].raw[0]}, this host speaks {schema.VERSION}; flash matching firmware"
            )
        ids = [m for m in seen if m.name == "identity"]
        if not ids:
            return
        ident = ids[-1].fields()
        if ident["schema_hash"] != SCHEMA_HASH:
            raise ProtocolMismatch(
                f"the board at {self.url} and this host have different message tables (schema "
                f"hash {ident['schema_hash']:#010x} there, {SCHEMA_HASH:#010x} here, "
                f"protocol 1.{ident['protocol_minor']} there, 1.{schema.PROTOCOL_MINOR} here): "
                "flash the firmware of this version (tensegrity flash)"
            )
        self.identity = ident

    def _learn_signer(self, seen: list[Message]) -> bool:
        """After nack 9 to get_info: whether a (new) way to sign was found to try again."""
        infos = [m for m in seen if m.name == "info"]
        if not infos or self.identity is None:
            raise AuthError(f"the board at {self.url} refused get_info as unauthenticated")
        board_id = int(infos[-1].raw[5])
        name = infos[-1].tail
        floor = int(self.identity["counter_floor"])
        signer = self.sender.signer
        if signer is None:
            try:
                key = keys.load_key(board_id)
            except keys.KeyFileError as e:
                raise AuthError(str(e)) from e
            if key is None:
                raise AuthError(
                    f"the board {name!r} (id {board_id:016x}) at {self.url} takes signed "
                    f"commands only, and this laptop has no key for it ({keys.key_path(board_id)}"
                    "): copy that file from the laptop that flashed it, or flash the board "
                    "again from here (tensegrity flash --port PORT, over USB) to give it a new key"
                )
            self.sender.signer = Signer(key)
            self.key_path = str(keys.key_path(board_id))
            if not self.sender.signer.raise_to(floor):
                raise AuthError(f"the board at {self.url} told an implausible counter floor")
            return True
        if floor >= signer.last and signer.raise_to(floor):
            return True  # the board's floor was ahead of our clock (it rebooted): again above it
        raise AuthError(
            f"the board {name!r} (id {board_id:016x}) at {self.url} refused our signature: "
            f"the key in {self.key_path} is not the key it holds (was it flashed from another "
            "laptop since?). Copy the key from there, or flash the board again from here"
        )

    # the robot interface
    def set_speeds(self, x: np.ndarray | list[float]) -> None:
        s = 2.0 * check_speeds(x) - 1.0
        self.command(
            "set_speeds", m1=float(s[0]), m2=float(s[1]), m3=float(s[2]), ttl_ms=self.ttl_ms
        )

    def hold(self, seconds: float) -> None:
        """Keep the current gait for `seconds`, with a heartbeat every 100 ms."""
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            if now - self._last_sent >= HEARTBEAT_S:
                self.command("heartbeat", host_ms=int(now * 1000) & 0xFFFFFFFF)
            else:
                self._pump()

    def stop(self) -> None:
        self.command("stop")

    def calibrate_imu(self, samples: int = 200, rate_hz: float = 50.0) -> None:
        """The gyro bias, averaged over `samples` readings with the robot at rest. The board
        answers when it is done (it keeps its link and safety rules running meanwhile);
        `rate_hz`, the slowest IMU a board may have (SPEC.md 4: 50 Hz), sets how long to wait
        before a retry."""
        self.command("calibrate_imu", answer_within_s=samples / rate_hz + 0.5, samples=samples)

    def reset_odometry(self) -> None:
        self.command("reset_odometry")

    def close(self) -> None:
        try:
            if self.port.is_open:
                self.stop()
        finally:
            self.port.close()
