"""Rules of SPEC.md 1-3: framing, the packet, and what a receiver does with a frame, in order.
Each rule tries the boundary cases that break it first, then hypothesis explores."""

from __future__ import annotations

import binascii
import struct

from cobs import cobs
from tensegrity_protocol import schema

from .board import GENTLE, Board, Violation, answer, show, wire, with_crc
from .registry import Settings, given_frames, rule

_HB = schema.BY_NAME["heartbeat"][0]


def _unanswered(board: Board, frame: bytes, what: str) -> None:
    before = board.heartbeat_after(frame)
    answered = [m for m in before if m.name in ("ack", "nack", "info", "identity")]
    if answered:
        raise Violation(f"{what} was answered {show(answered[0])}; it must be dropped", frame)


@rule("framing.resync", "1", "garbage, cut frames and idle delimiters cost only what they touch")
def resync(board: Board, s: Settings) -> int:
    from hypothesis import strategies as st

    hb, _ = board.packet(_HB, struct.pack("<I", 7))
    aimed = [
        b"",
        b"\x00\x00\x00",  # idle filler
        b"\x01\x00",  # the empty packet: short
        b"\x05\x00",  # a code byte past the end: framing
        b"\x05\x01\x02",  # unfinished, closed by what follows
        bytes(range(1, 256)) + b"\x00",  # a run of 255 non-zero bytes
        hb[: len(hb) // 2],  # a frame cut in half, then the next
        hb[:-1] + hb,  # a frame without its delimiter runs into the next: both lost
        b"\xff" * 300,  # past the longest frame: oversize
    ]
    for garbage in aimed:
        board.heartbeat_after(garbage + b"\x00")

    def check(b: Board, garbage: bytes) -> None:
        b.heartbeat_after(garbage + b"\x00\x00")

    return len(aimed) + given_frames(board, st.binary(max_size=300), check, s)


@rule("framing.longest", "2", "the longest frames are taken whole; one past is oversize")
def longest(board: Board, s: Settings) -> int:
    n = 0
    for sign in (False, True) if board.signs else (False,):
        # an unknown id with the longest payload: refused as unknown (nack 1), so read whole
        frame, seq = board.packet(0x7F, bytes(range(1, 256)), sign=sign)
        a = board.ask(frame, seq, 0x7F)
        if a is None or a.name != "nack" or a.raw[2] != schema.ERR_UNKNOWN_MSG:
            what = "signed" if sign else "unsigned"
            raise Violation(
                f"the longest {what} frame ({len(frame)} bytes) got {show(a)}, not nack 1", frame
            )
        n += 1
    # one byte past what a receiver keeps, then the next frame must still be heard
    board.heartbeat_after(b"\x01" * (schema.MAX_PACKET + 3) + b"\x00")
    # and one past with a valid CRC: a receiver that keeps more would decode it, and answer
    frame, seq = _one_past(board)
    _unanswered(board, frame, f"a frame of {len(frame) - 1} bytes with a valid CRC")
    return n + 2


def _one_past(board: Board) -> tuple[bytes, int]:
    """A frame one byte longer than a receiver keeps (SPEC.md 2: 279 bytes, the longest signed
    frame), whose packet has a valid CRC: an id and length a board would nack if it took it."""
    for _ in range(256):
        seq = board.next_seq() or board.next_seq()
        body = struct.pack("<BBBBB", 1, 1, seq, 0x7F, 255) + bytes(range(1, 256)) + b"\x5a" * 14
        packet = body + struct.pack("<I", binascii.crc32(body))
        frame = cobs.encode(packet) + b"\x00"
        if len(frame) - 1 == schema.MAX_PACKET + 3:  # 280: no zero split its full block
            return frame, seq
    raise AssertionError("no seq gives the kit a frame of 280 bytes")


@rule("framing.cobs", "1", "a final full block in either form, and a final 0x01 block, decode")
def cobs_forms(board: Board, s: Settings) -> int:

    # an unknown id whose packet ends with a run of 254 non-zero bytes: COBS ends it with an
    # 0xFF block; the non-canonical form adds a 0x01 block after it. Both are nack 1.
    for form in ("canonical", "with a 0x01 block after it"):
        for first in range(1, 256):
            seq = board.next_seq() or board.next_seq()
            body = struct.pack("<BBBBB", 1, 0, seq, 0x7F, 247) + bytes([first]) + b"\x5a" * 246
            packet = body + struct.pack("<I", binascii.crc32(body))
            if 0 not in packet[2:]:
                break
        frame = cobs.encode(packet) + b"\x00"
        if frame[-256] != 0xFF:
            raise AssertionError("the kit's own frame does not end with a full block")
        if form != "canonical":
            frame = frame[:-1] + b"\x01\x00"
        a = board.ask(frame, seq, 0x7F)
        if a is None or a.name != "nack" or a.raw[2] != schema.ERR_UNKNOWN_MSG:
            raise Violation(
                f"a packet ending in a full 254-byte block ({form}) got {show(a)}", frame
            )
    # a command whose CRC ends in 0x00: its frame ends with a 0x01 block (1 frame in 256)
    for host_ms in range(100000):
        frame, seq = board.packet(_HB, struct.pack("<I", host_ms))
        if frame[-2] == 0x01 and cobs.decode(frame[:-1])[-1] == 0:
            break
        board.seq = (board.seq - 1) & 0xFF  # not sent: its seq is free again
    a = board.ask(frame, seq, _HB)
    if a is None or a.name != "ack":
        raise Violation(f"a heartbeat whose CRC ends in 0x00 got {show(a)}, not ack", frame)
    # a last code byte one past the end: the bytes there would decode to a valid heartbeat,
    # CRC and all, if a decoder copied what is there; it must refuse it (framing)
    frame, seq = _past_the_end(board)
    _unanswered(board, frame, "a heartbeat whose last COBS code points one past the end")
    return 4


def _past_the_end(board: Board) -> tuple[bytes, int]:
    while True:
        frame, seq = board.packet(_HB, struct.pack("<I", 9))
        codes, at = [], 0
        while at < len(frame) - 1:
            codes.append(at)
            at += frame[at]
        last = codes[-1]
        if frame[last] < 0xFF:
            bad = bytearray(frame)
            bad[last] += 1
            return bytes(bad), seq


@rule("crc", "2, 3.3", "a frame whose CRC does not match is dropped unanswered")
def crc(board: Board, s: Settings) -> int:
    from hypothesis import strategies as st
    from tensegrity_protocol import strategies as ps

    def fresh() -> bytes:  # a new seq each time: a stale one would be dropped anyway
        frame, _ = board.packet(_HB, struct.pack("<I", 1), sign=False)
        return cobs.decode(frame[:-1])

    aimed = 0
    for bit in range(32):  # every bit of the CRC
        bad = bytearray(fresh())
        bad[len(bad) - 4 + bit // 8] ^= 1 << (bit % 8)
        _unanswered(board, wire(bytes(bad)), f"a heartbeat with CRC bit {bit} flipped")
        aimed += 1
    for i in range(5):  # every header byte, the CRC left as it was
        bad = bytearray(fresh())
        bad[i] ^= 0x40
        _unanswered(board, wire(bytes(bad)), f"a heartbeat with header byte {i} changed")
        aimed += 1

    def check(b: Board, drawn) -> None:
        (frame, case), i, x = drawn
        p = bytearray(cobs.decode(frame[:-1]))
        p[i % len(p)] ^= x
        _unanswered(b, wire(bytes(p)), "a frame with a bad CRC")

    strategy = st.tuples(
        ps.frames(names=("heartbeat", "reset_odometry", "get_info")),
        st.integers(0, 400),
        st.integers(1, 255),
    )
    return aimed + given_frames(board, strategy, check, s)


@rule("short", "3.2", "a packet under 9 bytes is dropped unanswered, whatever its CRC")
def short(board: Board, s: Settings) -> int:
    n = 0
    for size in range(0, 9):
        head = bytes([1, 0, board.next_seq(), _HB, 4, 0, 0, 0, 0])[: max(size - 4, 0)]
        packet = with_crc(head)[:size] if size < 4 else with_crc(head)
        _unanswered(board, wire(packet) if packet else b"\x01\x00", f"a {size}-byte packet")
        n += 1
    # the shortest packet that is not short: a command without payload, 9 bytes, is taken
    frame, seq = board.packet(schema.BY_NAME["reset_odometry"][0], sign=False)
    if not board.signs:
        a = board.ask(frame, seq, schema.BY_NAME["reset_odometry"][0])
        if a is None or a.name != "ack":
            raise Violation(f"a 9-byte reset_odometry (no payload) got {show(a)}, not ack", frame)
        n += 1
    return n


def _nack(board: Board, frame: bytes, seq: int, msg_id: int, error: int, what: str) -> None:
    a = board.ask(frame, seq, msg_id)
    if a is None or a.name != "nack" or a.raw[2] != error:
        raise Violation(f"{what} got {show(a)}, expected nack {error}", frame)


def _gentle_payload(ttl_ms: int = 300) -> bytes:
    g = int(GENTLE * 32767)
    return struct.pack("<hhhH", g, 0, -g, ttl_ms)


def _still(board: Board, what: str) -> None:
    m = board.motors(0.1)
    if m is not None and any(m):
        board.stop()
        raise Violation(f"motors at {m} after {what}")


@rule("refusals.version", "3.4", "a wire version other than 1 is nack 4, with its seq and id")
def version(board: Board, s: Settings) -> int:
    n = 0
    for v in (0, 2, 255):
        for msg_id, payload in ((_HB, struct.pack("<I", 0)), (0x01, _gentle_payload())):
            frame, seq = board.packet(msg_id, payload, version=v)
            _nack(board, frame, seq, msg_id, schema.ERR_VERSION, f"version {v}")
            n += 1
    _still(board, "a set_speeds of another version")
    return n


@rule("refusals.flags", "3.5", "a flag bit this revision does not define is nack 5")
def flags(board: Board, s: Settings) -> int:
    n = 0
    for bit in range(1, 8):
        frame, seq = board.packet(0x01, _gentle_payload(), flags=1 << bit)
        _nack(board, frame, seq, 0x01, schema.ERR_FLAGS, f"flag bit {bit}")
        n += 1
    _still(board, "a set_speeds with an unknown flag")
    if not board.signs:
        # SPEC.md 7: a board without a key takes signed and unsigned commands alike
        from ..codec import Signer

        other = Signer(bytes(range(32)), link_id=9)
        board.signer = other
        try:
            frame, seq = board.packet(_HB, struct.pack("<I", 0))
            a = board.ask(frame, seq, _HB)
        finally:
            board.signer = None
        if a is None or a.name != "ack":
            raise Violation(f"a signed heartbeat to a board without a key got {show(a)}", frame)
        n += 1
    return n


@rule("refusals.header_length", "3.6", "a length byte that is not the packet's is nack 2")
def header_length(board: Board, s: Settings) -> int:
    n = 0
    for delta in (-1, 1, -4, 251):
        frame, seq = board.packet(_HB, struct.pack("<I", 0), length=4 + delta)
        _nack(board, frame, seq, _HB, schema.ERR_BAD_LENGTH, f"a length byte {delta:+d}")
        n += 1
    # the length byte right for the message, the packet a byte longer or shorter than it says
    for payload in (b"\0" * 5, b"\0" * 3):
        frame, seq = board.packet(_HB, payload, length=4)
        what = f"a heartbeat's length byte 4 on a {len(payload)}-byte payload"
        _nack(board, frame, seq, _HB, schema.ERR_BAD_LENGTH, what)
        n += 1
    return n


@rule("refusals.unknown", "3, 3.7", "an unknown or board-to-host message id is nack 1")
def unknown(board: Board, s: Settings) -> int:
    ids = [0x00, 0x09, 0x10, 0x7F, 0x87, 0xC0, 0xFF] + [
        m[0] for m in schema.MESSAGES if m[0] >= 0x80
    ]
    for msg_id in ids:
        payload = b""
        if msg_id in schema.BY_ID:  # a board-to-host message, well formed
            entry = schema.BY_ID[msg_id]
            payload = bytes(struct.calcsize("<" + "".join(f[1] for f in entry[3])))
            if entry[4] is not None and entry[4][2] == "utf8":
                payload += b"x"
        frame, seq = board.packet(msg_id, payload)
        _nack(board, frame, seq, msg_id, schema.ERR_UNKNOWN_MSG, f"message id {msg_id:#04x}")
    return len(ids)


def _commands():
    for m in schema.MESSAGES:
        if m[2] == "h2b":
            size = struct.calcsize("<" + "".join(f[1] for f in m[3]))
            yield m, size


@rule("refusals.payload_length", "3.8", "a payload one byte short or long is nack 2")
def payload_length(board: Board, s: Settings) -> int:
    n = 0
    for m, size in _commands():
        for length in (size - 1, size + 1):
            if length < 0:
                continue
            frame, seq = board.packet(m[0], b"\x01" * length)
            _nack(board, frame, seq, m[0], schema.ERR_BAD_LENGTH, f"{m[1]} with {length} bytes")
            n += 1
    _still(board, "a set_speeds of the wrong length")
    return n


def _payload(entry, raw: dict) -> bytes:
    return struct.pack("<" + "".join(f[1] for f in entry[3]), *(raw[f[0]] for f in entry[3]))


_SAFE = {  # values that move nothing fast: the base the range rule changes one field of
    "set_speeds": {"m1": 0, "m2": 0, "m3": 0, "ttl_ms": 300},
    "set_config": {
        "telemetry_hz": 50,
        "kick_ms": 0,
        "kick_threshold": 127,
        "accel_range": 0,
        "gyro_range": 0,
        "link_timeout_ms": 250,
    },
    "heartbeat": {"host_ms": 0},
    "calibrate_imu": {"samples": 1},
}
_TYPE_RANGE = {"b": (-128, 127), "B": (0, 255), "h": (-32768, 32767), "H": (0, 65535)}


@rule("refusals.range", "3.9, 5", "one past a field's range is nack 3 and moves nothing")
def field_range(board: Board, s: Settings) -> int:
    n = 0
    for name, base in _SAFE.items():
        entry = schema.BY_NAME[name]
        for f in entry[3]:
            lo, hi = _TYPE_RANGE.get(f[1], (f[3], f[4]))
            for bad in (f[3] - 1, f[4] + 1):
                if not lo <= bad <= hi:
                    continue
                raw = dict(base, **{f[0]: bad})
                if name == "set_speeds" and f[0] == "ttl_ms":
                    raw.update(m1=int(GENTLE * 32767))  # would move, if taken
                frame, seq = board.packet(entry[0], _payload(entry, raw))
                _nack(board, frame, seq, entry[0], schema.ERR_OUT_OF_RANGE, f"{name}.{f[0]}={bad}")
                n += 1
    _still(board, "a set_speeds with ttl_ms out of range")
    # the range's own ends are taken
    cfg = _SAFE["set_config"]
    for field_name, values in (
        ("telemetry_hz", (500, 0)),
        ("kick_ms", (1000, 0)),
        ("kick_threshold", (0, 127)),
        ("accel_range", (3, 0)),
        ("gyro_range", (3, 0)),
        ("link_timeout_ms", (50, 250)),
    ):
        for v in values:
            entry = schema.BY_NAME["set_config"]
            frame, seq = board.packet(entry[0], _payload(entry, dict(cfg, **{field_name: v})))
            a = board.ask(frame, seq, entry[0])
            if a is None or a.name != "ack":
                raise Violation(f"set_config {field_name}={v} (in range) got {show(a)}", frame)
            n += 1
    board.must_ack("set_speeds", "set_speeds with ttl_ms 60000", m1=0, m2=0, m3=0, ttl_ms=60000)
    return n + 1


@rule("refusals.order", "3", "a frame that breaks two checks gets the nack of the first")
def order(board: Board, s: Settings) -> int:
    cases = [
        # (what, msg id, payload, header fields, the nack expected)
        ("version 2 and an unknown id", 0x09, b"", {"version": 2}, schema.ERR_VERSION),
        ("a bad flag and a bad length byte", _HB, b"\0" * 4, {"flags": 2, "length": 9}, 5),
        ("version 2 and a bad flag", _HB, b"\0" * 4, {"version": 2, "flags": 4}, 4),
        ("an unknown id with a payload", 0x0A, b"\0" * 9, {}, schema.ERR_UNKNOWN_MSG),
        ("a wrong length and a value out of range", 0x05, b"\xff" * 8, {}, 2),
        ("a bad length byte and a bad id", 0x0B, b"\0" * 3, {"length": 4}, 2),
    ]
    for what, msg_id, payload, header, error in cases:
        frame, seq = board.packet(msg_id, payload, **header)
        _nack(board, frame, seq, msg_id, error, what)
    return len(cases)


@rule("refusals.random", "3", "every malformed command is refused with the nack SPEC.md 3 names")
def refusals_random(board: Board, s: Settings) -> int:
    from tensegrity_protocol import strategies as ps

    def check(b: Board, drawn) -> None:
        frame, counter, error = drawn
        if error is None:  # a CRC case: covered by the crc rule
            return
        packet = cobs.decode(frame[:-1])
        seq, msg_id = packet[2], packet[3]
        a = answer(b.answer_to(frame, seq, msg_id), seq, msg_id)
        if a is None or a.name != "nack" or a.raw[2] != error:
            raise Violation(
                f"a frame the spec drops as {counter} got {show(a)}, expected nack {error}", frame
            )

    return given_frames(board, ps.malformed_frames("h2b"), check, s)
