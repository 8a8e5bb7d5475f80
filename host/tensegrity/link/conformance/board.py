"""The board under test, as the kit's rules see it: a port, a decoder, the kit's seq and signer,
frames built by hand (any header field, signed or not, the tag or counter chosen), and a log
of what each rule sent and got, shown when a rule meets something it did not expect."""

from __future__ import annotations

import binascii
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import serial
from cobs import cobs
from tensegrity_protocol import schema

from ..codec import Message, Signer, StreamDecoder, encode, encode_raw

GENTLE = 0.2  # the fastest any rule drives a motor, of full speed
GENTLE_RAW = int(GENTLE * 32767)
ANSWER_S = 0.5  # how long a rule waits for an answer the spec says must come
LOG_LINES = 12  # frames of the exchange shown with an unexpected error


class Violation(AssertionError):
    """The board broke a rule; `frame` is what it was sent."""

    def __init__(self, message: str, frame: bytes | None = None) -> None:
        super().__init__(message)
        self.frame = frame


class Late(Violation):
    """The board missed a time the rule sets (a deadline, a rate): measured again before it
    counts (see check), since a board that was interrupted once (a radio's retries, a busy
    host under a simulated board) is late once, and a late board is late every time."""


@dataclass
class Board:
    """The board under test: a port, a decoder, this checker's seq and signer."""

    url: str
    signer: Signer | None = None
    baudrate: int = 115200
    seq: int = 0
    telemetry: Message | None = None
    #: when the latest telemetry came (time.monotonic)
    telemetry_at: float | None = None
    #: before a reboot: (the board's uptime then, or None; when the reboot was asked for)
    before_reboot: tuple[tuple[int, float] | None, float] | None = None
    faults: list[Message] = field(default_factory=list)
    telemetry_log: list[Message] = field(default_factory=list)
    identity: dict | None = None
    info: dict | None = None
    key_source: str | None = None
    #: what this rule sent and got: ("sent", frame bytes) or ("got", message)
    exchange_log: list[tuple[str, object]] = field(default_factory=list)
    #: the seq of every frame the board sent this connection, in order (the latest 2000)
    seq_log: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.open()

    def open(self, timeout_s: float = 10.0) -> None:
        """Open the port (again, after a reboot: a USB device can take seconds to return)."""
        end = time.monotonic() + timeout_s
        while True:
            try:
                self.port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.01)
                break
            except (serial.SerialException, OSError):
                if time.monotonic() > end:
                    raise
                time.sleep(0.2)
        self.decoder = StreamDecoder()
        self.port.write(b"\x00")

    def close(self) -> None:
        self.port.close()

    @property
    def signs(self) -> bool:
        return self.signer is not None

    @property
    def tcp(self) -> bool:
        return self.url.startswith("socket://")

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def command(self, name: str, seq: int | None = None, signed: bool = True, **values) -> bytes:
        """A frame of a command (signed when this checker has a key and `signed`)."""
        s = self.next_seq() if seq is None else seq
        return encode(name, s, signer=self.signer if signed else None, **values)

    def raw_command(self, name: str, raw: dict, seq: int | None = None) -> bytes:
        s = self.next_seq() if seq is None else seq
        return encode_raw(name, s, raw, signer=self.signer)

    def packet(
        self,
        msg_id: int,
        payload: bytes = b"",
        seq: int | None = None,
        version: int = schema.VERSION,
        flags: int = 0,
        length: int | None = None,
        sign: bool = True,
        link_id: int | None = None,
        counter: int | None = None,
        tag: bytes | None = None,
    ) -> tuple[bytes, int]:
        """(a frame built by hand, its seq): any header field as given; signed (when this
        checker has a key and `sign`) with the trailer's link id, counter or tag as given."""
        s = self.next_seq() if seq is None else seq
        signer = self.signer if sign else None
        if signer is not None:
            flags |= schema.FLAG_SIGNED
        n = len(payload) if length is None else length
        packet = struct.pack("<BBBBB", version, flags, s, msg_id, n) + payload
        if signer is not None:
            lid = signer.link_id if link_id is None else link_id
            c = signer.counter() if counter is None else counter
            body = bytes([lid]) + c.to_bytes(6, "little")
            from ..codec import signature_tag

            packet += body + (signature_tag(signer.key, packet + body) if tag is None else tag)
        packet += struct.pack("<I", binascii.crc32(packet))
        return cobs.encode(packet) + b"\x00", s

    def write(self, data: bytes) -> None:
        self.exchange_log.append(("sent", data))
        self.last_write = time.monotonic()
        self.port.write(data)

    def read(self) -> list[Message]:
        data = self.port.read(4096)
        msgs = self.decoder.feed(data) if data else []
        out = []
        self.seq_log += [m.seq for m in msgs]
        if len(self.seq_log) > 2000:
            del self.seq_log[:1000]
        for m in msgs:
            if m.name == "telemetry":
                self.telemetry = m
                self.telemetry_at = time.monotonic()
                self.telemetry_log.append(m)
                if len(self.telemetry_log) > 2000:
                    del self.telemetry_log[:1000]
                continue
            self.exchange_log.append(("got", m))
            if m.name == "fault":
                self.faults.append(m)
            out.append(m)
        return out

    def drain(self, seconds: float = 0.05) -> list[Message]:
        got: list[Message] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            got += self.read()
        return got

    def exchange(
        self, data: bytes, until: Callable[[list[Message]], bool], seconds: float = ANSWER_S
    ) -> list[Message]:
        """Send data; what the board says until `until(messages)` or `seconds`."""
        self.write(data)
        got: list[Message] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            got += self.read()
            if until(got):
                break
        return got

    def answer_to(self, frame: bytes, seq: int, msg_id: int, seconds: float = ANSWER_S):
        """Send a frame; the messages up to its answer (ack or nack for seq and msg_id)."""
        return self.exchange(frame, lambda ms: answer(ms, seq, msg_id) is not None, seconds)

    def ask(self, frame: bytes, seq: int, msg_id: int, seconds: float = ANSWER_S):
        """Send a frame: its answer (ack or nack), or None."""
        return answer(self.answer_to(frame, seq, msg_id, seconds), seq, msg_id)

    def send(self, name: str, **values) -> Message | None:
        """A new command by name (signed when this checker signs): its answer, or None."""
        seq = self.next_seq()
        frame = encode(name, seq, signer=self.signer, **values)
        return self.ask(frame, seq, schema.BY_NAME[name][0])

    def must_ack(self, name: str, why: str = "", **values) -> None:
        got = self.send(name, **values)
        if got is None or got.name != "ack":
            raise Violation(f"{why or name} got {show(got)}, not ack")

    def heartbeat_after(self, data: bytes) -> list[Message]:
        """Send data, then a heartbeat; what came before the heartbeat's answer (which the
        board must give: it handles frames in order)."""
        seq = self.next_seq()
        hb = encode("heartbeat", seq, signer=self.signer, host_ms=0)
        got = self.exchange(data + hb, lambda ms: answer(ms, seq, 0x03) is not None)
        a = answer(got, seq, 0x03)
        if a is None or a.name != "ack":
            raise Violation(f"a valid heartbeat after it got {show(a)}, not an ack", data or None)
        return got[: got.index(a)]

    def motors(self, seconds: float = 0.15) -> tuple[float, float, float] | None:
        """The motor speeds of the latest telemetry after `seconds` (None: no telemetry)."""
        end = time.monotonic() + seconds
        self.telemetry = None
        while time.monotonic() < end or self.telemetry is None:
            self.read()
            if time.monotonic() > end + 0.5:
                return None
        f = self.telemetry.fields()
        return (f["m1"], f["m2"], f["m3"])

    def telemetry_after(self, m: Message, seconds: float = 0.5) -> Message | None:
        """The first telemetry frame the board sent after `m`, by its seq (SPEC.md 4: the
        frames to one connection are numbered in order), within `seconds`: what the board said
        right after it, whatever this host's scheduling did meanwhile. Clear telemetry_log
        before sending what `m` answers: it is searched whole."""
        end = time.monotonic() + seconds
        while True:
            for t in self.telemetry_log:
                if 1 <= (t.seq - m.seq) & 0xFF <= 127:
                    return t
            if time.monotonic() > end:
                return None
            self.read()

    def motors_raw(self, seconds: float = 0.15) -> tuple[int, int, int] | None:
        if self.motors(seconds) is None:
            return None
        r = self.telemetry.raw
        return (r[12], r[13], r[14])

    def gentle(self, ttl_ms: int = 2000, m: tuple[float, float, float] | None = None) -> None:
        m1, m2, m3 = (GENTLE, 0.0, -GENTLE) if m is None else m
        self.must_ack("set_speeds", "a gentle set_speeds", m1=m1, m2=m2, m3=m3, ttl_ms=ttl_ms)

    def stop(self) -> None:
        seq = self.next_seq()
        self.answer_to(encode("stop", seq, signer=self.signer), seq, 0x02)

    def session(self, kick_off: bool = True) -> list[Message]:
        """A new session (get_info): its info and identity remembered; what came with it.
        With kick_off, the session's kick is turned off (set_config), so that no motor starts
        at full speed: the kit drives them at GENTLE at most."""
        seq = self.next_seq()
        got = self.answer_to(encode("get_info", seq, signer=self.signer), seq, 0x04, 1.0)
        a = answer(got, seq, 0x04)
        if a is None or a.name != "ack":
            raise Violation(f"get_info got {show(a)}, not ack")
        for m in got:
            if m.name == "info":
                self.info = m.fields()
            elif m.name == "identity":
                self.identity = m.fields()
        if kick_off:
            self.no_kick()
        return got

    def no_kick(self, telemetry_hz: int = 50, link_timeout_ms: int = 250) -> None:
        """set_config without a kick (the other fields at SPEC.md's defaults)."""
        self.must_ack(
            "set_config",
            telemetry_hz=telemetry_hz,
            kick_ms=0,
            kick_threshold=1.0,
            accel_range=0,
            gyro_range=0,
            link_timeout_ms=link_timeout_ms,
        )

    def pump_until(self, cond: Callable[[], bool], seconds: float, heartbeat_s: float = 0.0):
        """Read (sending heartbeats every heartbeat_s when > 0) until cond() or seconds: the
        time it took, or None."""
        start = time.monotonic()
        next_hb = start
        while time.monotonic() - start < seconds:
            if heartbeat_s and time.monotonic() >= next_hb:
                next_hb += heartbeat_s
                seq = self.next_seq()
                self.write(encode("heartbeat", seq, signer=self.signer, host_ms=0))
            self.read()
            if cond():
                return time.monotonic() - start
        return None

    def uptime(self, seconds: float = 1.0) -> tuple[int, float] | None:
        """(the board's board_ms, this clock's time it came): from telemetry younger than
        half a second, else from the telemetry that comes within `seconds`; None if none."""
        t = self.telemetry_at
        if self.telemetry is None or t is None or time.monotonic() - t > 0.5:
            self.telemetry = None
            end = time.monotonic() + seconds
            while self.telemetry is None and time.monotonic() < end:
                self.read()
            if self.telemetry is None:
                return None
        return int(self.telemetry.raw[0]), self.telemetry_at

    def log_text(self) -> str:
        lines = []
        for kind, what in self.exchange_log[-LOG_LINES:]:
            if kind == "sent":
                lines.append(f"      sent {what.hex(' ')}")
            else:
                lines.append(f"      got  {describe(what)}")
        return "\n".join(lines)


class Peer:
    """A second TCP connection to the board under test, beside the kit's own: a newcomer."""

    def __init__(self, url: str) -> None:
        host, port = url[len("socket://") :].rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=2)
        self.sock.settimeout(0.02)
        self.decoder = StreamDecoder()
        self.msgs: list[Message] = []
        self.closed = False  # the board closed this connection

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def pump(self, seconds: float) -> list[Message]:
        """What the board sends this connection in `seconds` (less, if it closes it)."""
        got: list[Message] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end and not self.closed:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                data = b""
            if not data:
                self.closed = True
                break
            got += self.decoder.feed(data)
        self.msgs += got
        return got

    def ask(self, frame: bytes, seq: int, msg_id: int, seconds: float = ANSWER_S):
        """Send a frame: its answer (ack or nack), or None."""
        self.send(frame)
        end = time.monotonic() + seconds
        start = len(self.msgs)
        while time.monotonic() < end and not self.closed:
            self.pump(0.02)
            a = answer(self.msgs[start:], seq, msg_id)
            if a is not None:
                return a
        return None

    def close(self) -> None:
        self.sock.close()


def answer(msgs: list[Message], seq: int, msg_id: int) -> Message | None:
    for m in msgs:
        if m.name in ("ack", "nack") and m.raw[0] == seq and m.raw[1] == msg_id:
            return m
    return None


def show(m: Message | None) -> str:
    if m is None:
        return "no answer"
    if m.name == "nack":
        return f"nack {m.raw[2]}"
    return m.name


def describe(m: Message) -> str:
    if m.name in ("ack", "nack"):
        return f"{show(m)} (seq {m.raw[0]}, id {m.raw[1]:#04x})"
    if m.name == "fault":
        return f"fault {m.raw[0]} (detail {m.raw[2]})"
    if m.name == "log":
        return f"log {m.tail!r}"
    return m.name


def wire(packet: bytes) -> bytes:
    return cobs.encode(packet) + b"\x00"


def with_crc(packet: bytes) -> bytes:
    return packet + struct.pack("<I", binascii.crc32(packet))
