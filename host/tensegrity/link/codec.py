"""The host codec: messages to COBS frames and back (protocol/SPEC.md).

`encode` checks every field against the schema and refuses what is out of range, so nothing
malformed is ever sent. `StreamDecoder.feed` takes bytes in any chunks, returns the messages they
complete, counts what it drops, never raises on bad bytes and never buffers more than one frame.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Iterable
from typing import Any

from cobs import cobs
from tensegrity_protocol import schema

from .. import TensegrityError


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

    __slots__ = ("spec", "seq", "flags", "raw", "tail", "version")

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
        """Physical values (raw * scale; integers where the scale is 1)."""
        d: dict[str, Any] = {
            n: (r if s == 1 else r * s)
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
        r = int(v) if scale == 1 and isinstance(v, int) else round(v / scale)
        if not low <= r <= high:
            raise EncodeError(
                f"{name}.{fname} must be in [{_phys(low, scale)}, "
                f"{_phys(high, scale)}] {unit}, got {v!r}"
            )
        raw[fname] = r
    if spec.tail is not None:
        raw[spec.tail[0]] = values.get(spec.tail[0], "")
    return raw


def _phys(r: int, scale: float) -> str:
    return str(r) if scale == 1 else f"{r * scale:g}"


def encode_packet(
    msg_id: int, seq: int, payload: bytes, flags: int = 0, version: int = schema.VERSION
) -> bytes:
    """Header + payload + CRC-32, COBS-encoded, with the 0x00 delimiter: one frame on the wire."""
    if not 0 <= seq <= 255:
        raise EncodeError(f"seq must be in [0, 255], got {seq!r}")
    if len(payload) > schema.MAX_PAYLOAD:
        raise EncodeError(f"payload is {len(payload)} bytes; at most {schema.MAX_PAYLOAD}")
    packet = _HEADER.pack(version, flags, seq, msg_id, len(payload)) + payload
    packet += _CRC.pack(binascii.crc32(packet))
    return cobs.encode(packet) + b"\x00"


def encode_raw(name: str, seq: int, raw: dict[str, Any], flags: int = 0) -> bytes:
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
            raise EncodeError(f"{name}.{tname} must be ASCII, got {text!r}") from None
        if len(data) > max_len:
            raise EncodeError(f"{name}.{tname} is {len(data)} bytes; at most {max_len}")
        payload += data
    return encode_packet(spec.msg_id, seq, payload, flags)


def encode(name: str, seq: int, **values: Any) -> bytes:
    """A frame from physical values: encode("set_speeds", 7, m1=1.0, m2=-1, m3=0, ttl_ms=0)."""
    return encode_raw(name, seq, to_raw(name, values))


def decode_packet(packet: bytes) -> Message:
    """A COBS-decoded packet to a message; raises DecodeError naming the reason."""
    n = len(packet)
    if n < schema.HEADER_LEN + schema.CRC_LEN:
        raise DecodeError("short", f"packet of {n} bytes is shorter than header + CRC")
    if binascii.crc32(packet[:-4]) != _CRC.unpack_from(packet, n - 4)[0]:
        raise DecodeError("crc", "CRC mismatch")
    version, flags, seq, msg_id, length = _HEADER.unpack_from(packet)
    if length != n - schema.HEADER_LEN - schema.CRC_LEN:
        raise DecodeError(
            "length",
            f"header says {length} payload bytes, frame has "
            f"{n - schema.HEADER_LEN - schema.CRC_LEN}",
        )
    if version != schema.VERSION:
        raise DecodeError(
            "version", f"protocol version {version}, this side speaks {schema.VERSION}"
        )
    if flags & ~schema.FLAGS_KNOWN:
        raise DecodeError("flags", f"unsupported flags 0x{flags:02x}")
    spec = SPECS_BY_ID.get(msg_id)
    if spec is None:
        raise DecodeError("unknown", f"unknown message id 0x{msg_id:02x}")
    size = spec.struct.size
    tail = None
    if spec.tail is None:
        if length != size:
            raise DecodeError("length", f"{spec.name} has {size} payload bytes, got {length}")
    else:
        tname, max_len, kind = spec.tail
        if not size <= length <= size + max_len:
            raise DecodeError(
                "length", f"{spec.name} has {size}..{size + max_len} payload bytes, got {length}"
            )
        try:
            tail = packet[schema.HEADER_LEN + size : n - 4].decode(
                "ascii" if kind == "ascii" else "utf-8"
            )
        except UnicodeDecodeError:
            raise DecodeError("range", f"{spec.name}.{tname} is not {kind}") from None
    raw = spec.struct.unpack_from(packet, schema.HEADER_LEN)
    for r, low, high in zip(raw, spec.lows, spec.highs, strict=True):
        if not low <= r <= high:
            raise DecodeError("range", f"{spec.name}: a field is out of range")
    return Message(spec, seq, flags, raw, tail, version)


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
        buf += data
        start = 0
        while True:
            end = buf.find(0, start)
            if end < 0:
                break
            chunk = bytes(buf[start:end])
            start = end + 1
            if self._discarding:
                self._discarding = False
                continue
            if not chunk:
                continue  # back-to-back delimiters: idle line, not an error
            if len(chunk) > schema.MAX_FRAME - 1:
                self.counters["oversize"] += 1
                self.last_error = DecodeError("oversize", "no delimiter within a maximum frame")
                continue
            msg = self._decode(chunk)
            if msg is not None:
                out.append(msg)
        del buf[:start]
        if len(buf) > schema.MAX_FRAME - 1:
            self.counters["oversize"] += 1
            self.last_error = DecodeError("oversize", "no delimiter within a maximum frame")
            buf.clear()
            self._discarding = True
        return out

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
