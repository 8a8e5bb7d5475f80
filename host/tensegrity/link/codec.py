"""The host codec: messages to COBS frames and back (protocol/SPEC.md).

`encode` checks every field against the schema and refuses what is out of range, so nothing
malformed is ever sent. `StreamDecoder.feed` takes bytes in any chunks, returns the messages they
complete, counts what it drops, never raises on bad bytes and never buffers more than one frame.
Encoding and decoding mirror each other step by step (fields, rounding, tail, signature, CRC,
COBS), so a reader checking one against SPEC.md checks the other: it reads better whole.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Iterable
from typing import Any

from cobs import cobs
from tensegrity_protocol import schema
from tensegrity_protocol.fingerprint import schema_hash

from .. import TensegrityError

#: this host's message table, fingerprinted as the identity message carries it (SPEC.md 5)
SCHEMA_HASH = schema_hash(schema.MESSAGES)


class CodecError(TensegrityError):
    """Base of the codec's errors."""


class EncodeError(CodecError, ValueError):
    """A message cannot be encoded: unknown name, missing or out-of-range field."""


class DecodeError(CodecError):
    """A frame is not a valid message; `reason` is the counter it goes to."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


_HEADER = struct.Struct(schema.HEADER_FMT)
_CRC = struct.Struct("<I")


class _Spec:
    """A schema entry compiled for speed."""

    __slots__ = (
        "msg_id",
        "name",
        "direction",
        "fields",
        "names",
        "struct",
        "tail",
        "scales",
        "lows",
        "highs",
    )

    def __init__(self, entry: tuple[Any, ...]) -> None:
        self.msg_id, self.name, self.direction, self.fields, self.tail = entry
        self.names = tuple(f[0] for f in self.fields)
        self.struct = struct.Struct(schema.struct_format(self.fields))
        self.scales = tuple(f[2] for f in self.fields)
        self.lows = tuple(f[3] for f in self.fields)
        self.highs = tuple(f[4] for f in self.fields)


SPECS_BY_ID: dict[int, _Spec] = {m[0]: _Spec(m) for m in schema.MESSAGES}
SPECS_BY_NAME: dict[str, _Spec] = {s.name: s for s in SPECS_BY_ID.values()}


class Message:
    """A decoded message. `raw` holds the wire integers; `fields()` the physical values."""

    __slots__ = ("spec", "seq", "flags", "raw", "tail", "version", "signature")

    def __init__(
        self,
        spec: _Spec,
        seq: int,
        flags: int,
        raw: tuple[int, ...],
        tail: str | None,
        version: int = schema.VERSION,
    ) -> None:
        self.spec = spec
        self.seq = seq
        self.flags = flags
        self.raw = raw
        self.tail = tail
        self.version = version
        #: a signed frame's (link id, counter, tag, the bytes signed before the trailer)
        self.signature: tuple[int, int, bytes, bytes] | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def msg_id(self) -> int:
        return self.spec.msg_id

    def raw_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(zip(self.spec.names, self.raw, strict=True))
        if self.spec.tail is not None:
            d[self.spec.tail[0]] = self.tail
        return d

    def fields(self) -> dict[str, Any]:
        """Physical values (raw / N for a scale 1/N, SPEC.md 5; integers where it is 1)."""
        d: dict[str, Any] = {
            n: (r if s == 1 else r / _per_unit(s))
            for n, r, s in zip(self.spec.names, self.raw, self.spec.scales, strict=True)
        }
        if self.spec.tail is not None:
            d[self.spec.tail[0]] = self.tail
        return d

    def __getitem__(self, key: str) -> Any:
        return self.fields()[key]

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Message)
            and self.spec is other.spec
            and self.seq == other.seq
            and self.flags == other.flags
            and self.raw == other.raw
            and self.tail == other.tail
        )

    def __hash__(self) -> int:
        return hash((self.spec.msg_id, self.seq, self.raw, self.tail))

    def __repr__(self) -> str:
        return f"Message({self.name!r}, seq={self.seq}, {self.raw_dict()!r})"


def _spec(name: str) -> _Spec:
    try:
        return SPECS_BY_NAME[name]
    except KeyError:
        raise EncodeError(
            f"unknown message {name!r}; allowed: {', '.join(SPECS_BY_NAME)}"
        ) from None


def to_raw(name: str, values: dict[str, Any]) -> dict[str, Any]:
    """Physical values to wire integers, checking each against its range."""
    spec = _spec(name)
    raw: dict[str, Any] = {}
    unknown = set(values) - set(spec.names) - ({spec.tail[0]} if spec.tail else set())
    if unknown:
        raise EncodeError(
            f"{name}: unknown field(s) {', '.join(sorted(unknown))}; "
            f"fields: {', '.join(spec.names) or 'none'}"
        )
    for fname, _code, scale, low, high, unit in spec.fields:
        if fname not in values:
            raise EncodeError(f"{name}: field {fname} is missing")
        v = values[fname]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise EncodeError(f"{name}.{fname} must be a number, got {v!r}")
        if not math.isfinite(v):
            raise EncodeError(f"{name}.{fname} must be finite, got {v!r}")
        r = int(v) if scale == 1 and isinstance(v, int) else round_half_away(v * _per_unit(scale))
        if not low <= r <= high:
            raise EncodeError(
                f"{name}.{fname} must be in [{_phys(low, scale)}, "
                f"{_phys(high, scale)}] {unit}, got {v!r}"
            )
        raw[fname] = r
    if spec.tail is not None:
        raw[spec.tail[0]] = values.get(spec.tail[0], "")
    return raw


def _per_unit(scale: float) -> int:
    """N of a scale 1/N (or the scale itself where it is a whole number): SPEC.md 5 rounds
    x * N, one rounded double product, not x / scale (x / (1/N) rounds twice and differs near
    halves: 0.0051423688467055265 at 1/32767 is 168.5 - 2e-14 by x * N, 169 by x / scale)."""
    return int(round(1 / scale)) if scale < 1 else int(scale)


def round_half_away(x: float) -> int:
    """The nearest integer, halves away from zero (C's lround): SPEC.md 5. Exact for every
    double: |x| - floor(|x|) is computed without rounding, where floor(|x| + 0.5) would round
    the sum first (0.49999999999999994 + 0.5 is 1.0 in doubles, and lround gives 0)."""
    a = abs(x)
    r = math.floor(a)
    if a - r >= 0.5:
        r += 1
    return r if x >= 0 else -r


def _phys(r: int, scale: float) -> str:
    return str(r) if scale == 1 else f"{r * scale:g}"


class Signer:
    """Signs commands (SPEC.md 7) with a board's key, as link `link_id`. The counter is this
    host's clock in 10-us units, so that it grows across runs without being stored; it never
    repeats within a run, and it jumps ahead to a board's floor when the board says (after a
    reboot the board's floor can lie ahead of the clock)."""

    #: how far ahead of the clock a board's floor may lie and still be taken: more is a
    #: forged identity trying to use up the counter (its 48 bits last 89 years of clock)
    MAX_AHEAD = 1 << 32

    def __init__(self, key: bytes, link_id: int = 1) -> None:
        if len(key) != schema.KEY_LEN:
            raise EncodeError(f"a signing key is {schema.KEY_LEN} bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise EncodeError(f"link_id must be in [0, 255], got {link_id!r}")
        self.key = bytes(key)
        self.link_id = link_id
        self._last = 0

    def __repr__(self) -> str:  # never the key
        return f"Signer(link_id={self.link_id})"

    @staticmethod
    def clock() -> int:
        import time

        return int(time.time() * 100_000)  # 10-us units since 1970

    def counter(self) -> int:
        now = max(self.clock(), self._last + 1)
        if now > COUNTER_MAX:
            raise EncodeError("the signing counter is used up: give the board a new key")
        self._last = now
        return now

    @property
    def last(self) -> int:
        """The last counter this signer gave."""
        return self._last

    def raise_to(self, floor: int) -> bool:
        """Count on from above a board's floor; False (and nothing changed) if the floor is
        implausibly far ahead of this host's clock."""
        if floor > self.clock() + self.MAX_AHEAD:
            return False
        self._last = max(self._last, floor)
        return True

    def trailer(self, signed: bytes, counter: int | None = None) -> bytes:
        """link id, counter, tag for the packet bytes `signed` (header and payload)."""
        c = self.counter() if counter is None else counter
        body = bytes([self.link_id]) + c.to_bytes(6, "little")
        return body + signature_tag(self.key, signed + body)


COUNTER_MAX = (1 << 48) - 1


def signature_tag(key: bytes, data: bytes) -> bytes:
    """The first 48 bits of HMAC-SHA256(key, data)."""
    import hmac

    return hmac.new(key, data, "sha256").digest()[: schema.SIG_LEN - 7]


def encode_packet(
    msg_id: int,
    seq: int,
    payload: bytes,
    flags: int = 0,
    version: int = schema.VERSION,
    signer: Signer | None = None,
    counter: int | None = None,
) -> bytes:
    """Header + payload (+ the signature trailer) + CRC-32, COBS-encoded, with the 0x00
    delimiter: one frame on the wire."""
    if not 0 <= seq <= 255:
        raise EncodeError(f"seq must be in [0, 255], got {seq!r}")
    if len(payload) > schema.MAX_PAYLOAD:
        raise EncodeError(f"payload is {len(payload)} bytes; at most {schema.MAX_PAYLOAD}")
    if signer is not None:
        flags |= schema.FLAG_SIGNED
    packet = _HEADER.pack(version, flags, seq, msg_id, len(payload)) + payload
    if signer is not None:
        packet += signer.trailer(packet, counter)
    packet += _CRC.pack(binascii.crc32(packet))
    return cobs.encode(packet) + b"\x00"


def encode_raw(
    name: str, seq: int, raw: dict[str, Any], flags: int = 0, signer: Signer | None = None
) -> bytes:
    """Wire integers to a frame; the integers are range-checked too."""
    spec = _spec(name)
    values = []
    for fname, _code, _scale, low, high, _unit in spec.fields:
        if fname not in raw:
            raise EncodeError(f"{name}: field {fname} is missing")
        r = raw[fname]
        if isinstance(r, bool) or not isinstance(r, int) or not low <= r <= high:
            raise EncodeError(f"{name}.{fname} must be an integer in [{low}, {high}], got {r!r}")
        values.append(r)
    payload = spec.struct.pack(*values)
    if spec.tail is not None:
        tname, max_len, kind = spec.tail
        text = raw.get(tname, "")
        if not isinstance(text, str):
            raise EncodeError(f"{name}.{tname} must be a string, got {text!r}")
        try:
            data = text.encode("ascii" if kind == "ascii" else "utf-8")
        except UnicodeEncodeError:
            raise EncodeError(f"{name}.{tname} must be {kind}, got {text!r}") from None
        if not _tail_ok(data, kind):
            what = "printable ASCII" if kind == "ascii" else "UTF-8 without NUL"
            raise EncodeError(f"{name}.{tname} must be {what}, got {text!r}")
        if len(data) > max_len:
            raise EncodeError(f"{name}.{tname} is {len(data)} bytes; at most {max_len}")
        payload += data
    return encode_packet(spec.msg_id, seq, payload, flags, signer=signer)


def encode(name: str, seq: int, signer: Signer | None = None, **values: Any) -> bytes:
    """A frame from physical values: encode("set_speeds", 7, m1=1.0, m2=-1, m3=0, ttl_ms=0)."""
    return encode_raw(name, seq, to_raw(name, values), signer=signer)


def _tail_ok(data: bytes, kind: str) -> bool:
    """SPEC.md 5: an ascii tail is printable ASCII (0x20-0x7E); a utf8 tail is strict UTF-8
    (no surrogates, nothing above U+10FFFF: Python's codec checks those) without NUL."""
    if kind == "ascii":
        return all(0x20 <= b <= 0x7E for b in data)
    return 0 not in data


def decode_packet(packet: bytes) -> Message:
    """A COBS-decoded packet to a message; raises DecodeError naming the reason.

    The checks of SPEC.md 3, in its order: short, crc (the last 4 bytes), version, flags,
    length, unknown, length of the payload, range. A signed frame's trailer is parsed here
    (Message.signature) and verified by the receiver, which holds the key."""
    n = len(packet)
    if n < schema.HEADER_LEN + schema.CRC_LEN:
        raise DecodeError("short", f"packet of {n} bytes is shorter than header + CRC")
    if binascii.crc32(packet[:-4]) != _CRC.unpack_from(packet, n - 4)[0]:
        raise DecodeError("crc", "CRC mismatch")
    version, flags, seq, msg_id, length = _HEADER.unpack_from(packet)
    if version != schema.VERSION:
        raise DecodeError(
            "version", f"protocol version {version}, this side speaks {schema.VERSION}"
        )
    if flags & ~schema.FLAGS_KNOWN:
        raise DecodeError("flags", f"unsupported flags 0x{flags:02x}")
    trailer = schema.SIG_LEN if flags & schema.FLAG_SIGNED else 0
    if length != n - schema.HEADER_LEN - trailer - schema.CRC_LEN:
        raise DecodeError(
            "length",
            f"header says {length} payload bytes, frame has "
            f"{n - schema.HEADER_LEN - trailer - schema.CRC_LEN}",
        )
    spec = SPECS_BY_ID.get(msg_id)
    if spec is None:
        raise DecodeError("unknown", f"unknown message id 0x{msg_id:02x}")
    size = spec.struct.size
    tail = None
    end = schema.HEADER_LEN + length
    if spec.tail is None:
        if length != size:
            raise DecodeError("length", f"{spec.name} has {size} payload bytes, got {length}")
    else:
        tname, max_len, kind = spec.tail
        if not size <= length <= size + max_len:
            raise DecodeError(
                "length", f"{spec.name} has {size}..{size + max_len} payload bytes, got {length}"
            )
        data = packet[schema.HEADER_LEN + size : end]
        try:
            tail = data.decode("ascii" if kind == "ascii" else "utf-8")
        except UnicodeDecodeError:
            raise DecodeError("range", f"{spec.name}.{tname} is not {kind}") from None
        if not _tail_ok(data, kind):
            raise DecodeError("range", f"{spec.name}.{tname} has a byte not allowed")
    raw = spec.struct.unpack_from(packet, schema.HEADER_LEN)
    for r, low, high in zip(raw, spec.lows, spec.highs, strict=True):
        if not low <= r <= high:
            raise DecodeError("range", f"{spec.name}: a field is out of range")
    msg = Message(spec, seq, flags, raw, tail, version)
    if trailer:
        t = packet[end : end + trailer]
        msg.signature = (t[0], int.from_bytes(t[1:7], "little"), bytes(t[7:]), bytes(packet[:end]))
    return msg


def verify(msg: Message, key: bytes) -> bool:
    """Whether a signed message's tag is the one `key` gives (constant-time compare)."""
    import hmac

    if msg.signature is None:
        return False
    link_id, counter, tag, signed = msg.signature
    body = bytes([link_id]) + counter.to_bytes(6, "little")
    return hmac.compare_digest(tag, signature_tag(key, signed + body))


def decode_frame(frame: bytes) -> Message:
    """One frame (with or without its 0x00 delimiter) to a message."""
    if frame.endswith(b"\x00"):
        frame = frame[:-1]
    try:
        packet = cobs.decode(frame)
    except cobs.DecodeError as e:
        raise DecodeError("framing", f"bad COBS: {e}") from None
    return decode_packet(packet)


COUNTERS = (
    "frames",
    "framing",
    "short",
    "crc",
    "length",
    "version",
    "flags",
    "unknown",
    "range",
    "oversize",
)


class StreamDecoder:
    """Bytes in, messages out. Bad frames are counted in `counters`, never raised.

    The buffer never holds more than one maximum-size frame: a longer run of bytes without a
    delimiter is dropped (counted as oversize) up to the next delimiter.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.last_error: DecodeError | None = None

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        out: list[Message] = []
        buf = self._buf
        if self._discarding:
            # an oversized run, counted once: drop up to and with its delimiter
            data = bytes(data)
            end = data.find(0)
            if end < 0:
                return out
            self._discarding = False
            data = data[end + 1 :]
        buf += data
        start = 0
        while True:
            end = buf.find(0, start)
            if end < 0:
                break
            chunk = bytes(buf[start:end])
            start = end + 1
            if not chunk:
                continue  # back-to-back delimiters: idle line, not an error
            if len(chunk) > schema.MAX_FRAME - 1:
                self._oversize()
                continue
            msg = self._decode(chunk)
            if msg is not None:
                out.append(msg)
        del buf[:start]
        if len(buf) > schema.MAX_FRAME - 1:
            self._oversize()
            buf.clear()
            self._discarding = True
        return out

    def _oversize(self) -> None:
        self.counters["oversize"] += 1
        self.last_error = DecodeError("oversize", "no delimiter within a maximum frame")

    def _decode(self, chunk: bytes) -> Message | None:
        try:
            packet = cobs.decode(chunk)
        except cobs.DecodeError as e:
            self.counters["framing"] += 1
            self.last_error = DecodeError("framing", f"bad COBS: {e}")
            return None
        try:
            msg = decode_packet(packet)
        except DecodeError as e:
            self.counters[e.reason] += 1
            self.last_error = e
            return None
        self.counters["frames"] += 1
        return msg

    def feed_all(self, chunks: Iterable[bytes]) -> list[Message]:
        out: list[Message] = []
        for c in chunks:
            out += self.feed(c)
        return out
