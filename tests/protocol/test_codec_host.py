"""Property tests of the host codec (protocol/SPEC.md)."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensegrity.link.codec import (
    SPECS_BY_NAME,
    DecodeError,
    EncodeError,
    StreamDecoder,
    decode_frame,
    encode,
    encode_raw,
)
from tensegrity_protocol import schema
from tensegrity_protocol.strategies import messages

FAST = settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow], deadline=None)


@FAST
@given(messages())
def test_round_trip_every_message(case):
    name, seq, raw = case
    frame = encode_raw(name, seq, raw)
    assert frame.endswith(b"\x00") and frame.count(0) == 1
    assert len(frame) <= schema.MAX_FRAME
    msg = decode_frame(frame)
    assert (msg.name, msg.seq, msg.flags) == (name, seq, 0)
    assert msg.raw_dict() == raw


@FAST
@given(messages())
def test_physical_values_round_trip(case):
    name, seq, raw = case
    spec = SPECS_BY_NAME[name]
    physical = decode_frame(encode_raw(name, seq, raw)).fields()
    again = decode_frame(encode(name, seq, **physical))
    assert again.raw_dict() == raw
    for fname, scale in zip(spec.names, spec.scales, strict=True):
        assert physical[fname] == pytest.approx(raw[fname] * scale)


@FAST
@given(messages(), st.data())
def test_every_single_bit_flip_is_rejected(case, data):
    frame = encode_raw(*case)
    for bit in range((len(frame) - 1) * 8):
        corrupted = bytearray(frame)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        dec = StreamDecoder()
        assert dec.feed(bytes(corrupted)) == [], f"bit {bit} flipped was accepted"


@FAST
@given(messages())
def test_every_truncation_is_rejected(case):
    frame = encode_raw(*case)
    for cut in range(len(frame) - 1):
        assert StreamDecoder().feed(frame[:cut] + b"\x00") == []


@FAST
@given(messages(), st.integers(0, 300), st.integers(0, 255))
def test_any_inserted_byte_is_rejected(case, where, byte):
    frame = encode_raw(*case)
    i = where % len(frame)
    got = StreamDecoder().feed(frame[:i] + bytes([byte]) + frame[i:])
    if byte == 0 and i in (0, len(frame) - 1):
        # a 0x00 before the frame or next to its delimiter is only an idle delimiter
        assert got == [decode_frame(frame)]
    else:
        assert got == []


@FAST
@given(st.binary(max_size=600), st.lists(messages(), min_size=2, max_size=6))
def test_resynchronises_within_one_frame_after_garbage(garbage, cases):
    frames = [encode_raw(*c) for c in cases]
    got = StreamDecoder().feed(garbage + b"".join(frames))
    expected = [decode_frame(f) for f in frames]
    # the first frame may be lost to the garbage glued to it; all the others arrive, in order
    assert got == expected or got == expected[1:]


@FAST
@given(st.lists(messages(), min_size=1, max_size=8), st.data())
def test_any_split_into_chunks_gives_the_same_messages(cases, data):
    stream = b"".join(encode_raw(*c) for c in cases)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=20)))
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    whole = StreamDecoder().feed(stream)
    dec = StreamDecoder()
    assert dec.feed_all(chunks) == whole
    assert len(whole) == len(cases)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=400), max_size=12))
def test_arbitrary_bytes_never_raise_and_memory_stays_bounded(chunks):
    dec = StreamDecoder()
    for c in chunks:
        dec.feed(c)
        assert dec.buffered <= schema.MAX_FRAME - 1


def test_a_long_run_without_delimiter_is_dropped_and_counted():
    dec = StreamDecoder()
    for _ in range(100):
        dec.feed(b"\x07" * 100)
        assert dec.buffered < schema.MAX_FRAME
    assert dec.counters["oversize"] >= 1
    assert dec.feed(b"\x00" + encode("stop", 1)) == [decode_frame(encode("stop", 1))]


@pytest.mark.parametrize(
    "name,fields,text",
    [
        ("set_speeds", dict(m1=1.01, m2=0, m3=0, ttl_ms=0), "set_speeds.m1 must be in [-1, 1]"),
        ("set_speeds", dict(m1=0, m2=float("nan"), m3=0, ttl_ms=0), "m2 must be finite"),
        ("set_speeds", dict(m1=0, m2=0, m3=0, ttl_ms=60001), "ttl_ms must be in [0, 60000] ms"),
        ("set_speeds", dict(m1=0, m2=0, m3=0), "ttl_ms is missing"),
        ("set_speeds", dict(m1=0, m2=0, m3=0, ttl_ms=0, m4=1), "unknown field(s) m4"),
        (
            "set_config",
            dict(
                telemetry_hz=501,
                kick_ms=0,
                kick_threshold=0,
                accel_range=0,
                gyro_range=0,
                link_timeout_ms=250,
            ),
            "telemetry_hz must be in [0, 500]",
        ),
        (
            "set_config",
            dict(
                telemetry_hz=50,
                kick_ms=0,
                kick_threshold=0,
                accel_range=0,
                gyro_range=0,
                link_timeout_ms=10,
            ),
            "link_timeout_ms must be in [50,",
        ),
        (
            "info",
            dict(
                protocol=1,
                fw_major=0,
                fw_minor=0,
                fw_patch=0,
                n_motors=3,
                board_id=1,
                board="x" * 33,
            ),
            "at most 32",
        ),
        ("log", dict(level=1, text="é"), None),
        ("fly", {}, "unknown message 'fly'"),
    ],
)
def test_out_of_range_fields_are_refused_at_encode(name, fields, text):
    if text is None:
        decode_frame(encode(name, 1, **fields))  # UTF-8 is allowed in a log
        return
    with pytest.raises(EncodeError) as e:
        encode(name, 1, **fields)
    assert text in str(e.value)


def test_seq_out_of_range_and_bad_frame_errors_name_the_reason():
    with pytest.raises(EncodeError, match="seq"):
        encode("stop", 256)
    with pytest.raises(DecodeError) as e:
        decode_frame(b"\x05\x01\x02\x00")
    assert e.value.reason == "framing"


def test_an_oversize_run_counts_once_however_it_is_chunked():
    from tensegrity.link.codec import StreamDecoder, encode

    stream = b"\x05" * 534 + b"\x00" + encode("stop", 1)
    for cuts in ([], [1, 267, 534], [1, 266, 267], list(range(1, len(stream)))):
        dec = StreamDecoder()
        msgs = []
        edges = [0, *cuts, len(stream)]
        for a, b in zip(edges, edges[1:], strict=False):
            msgs += dec.feed(stream[a:b])
        assert dec.counters["oversize"] == 1, cuts
        assert [m.name for m in msgs] == ["stop"]


def test_physical_values_round_half_away_from_zero_as_c_lround():
    from tensegrity.link.codec import to_raw

    # exact halves: Python's round() gives 0, -2 and 2 (half to even); SPEC.md 5 says 1, -3, 3
    assert to_raw("telemetry", dict.fromkeys(_TELEMETRY, 0) | {"battery": 0.01})["battery"] == 1
    assert to_raw("telemetry", dict.fromkeys(_TELEMETRY, 0) | {"ax": -0.0025})["ax"] == -3
    assert to_raw("telemetry", dict.fromkeys(_TELEMETRY, 0) | {"ax": 0.0025})["ax"] == 3


def test_rounding_is_lround_at_the_ulps_around_every_half():
    # SPEC.md 5 says C's lround of x * N: exact halves go away from zero, and the doubles next
    # to a half go to the nearer integer; floor(|x| + 0.5) gave 1 for 0.49999999999999994
    import math
    from fractions import Fraction

    from tensegrity.link.codec import round_half_away, to_raw

    def lround(x: float) -> int:  # on exact rationals: no double arithmetic at all
        f = abs(Fraction(x))
        r = math.floor(f)
        r += f - r >= Fraction(1, 2)
        return r if x >= 0 else -r

    halves = [k + 0.5 for k in range(0, 70000, 7)] + [2.0**e + 0.5 for e in range(1, 52)]
    for h in halves:
        for x in (math.nextafter(h, 0), h, math.nextafter(h, math.inf)):
            for v in (x, -x):
                assert round_half_away(v) == lround(v), v
    assert round_half_away(0.49999999999999994) == 0
    # the board-to-host fields whose x * N lands just below a half
    zero = dict.fromkeys(_TELEMETRY, 0)
    assert to_raw("telemetry", zero | {"battery": 0.009999999999999998})["battery"] == 0
    assert to_raw("telemetry", zero | {"roll": 4.9999999999999996e-05})["roll"] == 0
    assert to_raw("telemetry", zero | {"roll": -4.9999999999999996e-05})["roll"] == 0


def test_physical_values_are_multiplied_by_n_not_divided_by_the_scale():
    # SPEC.md 5: raw = round(x * N) in doubles, N the integer of scale 1/N; x / (1/N) rounds
    # twice and differs near halves (892 of 327,670 set_speeds values)
    from tensegrity.link.codec import to_raw

    speeds = {"m1": 0.0051423688467055265, "m2": 0.0, "m3": 0.0, "ttl_ms": 0}
    assert 0.0051423688467055265 / (1 / 32767) >= 168.5  # the double division's answer: 169
    assert to_raw("set_speeds", speeds)["m1"] == 168
    config = {
        "telemetry_hz": 50,
        "kick_ms": 0,
        "kick_threshold": 0.06692913385826771,
        "accel_range": 0,
        "gyro_range": 0,
        "link_timeout_ms": 250,
    }
    assert to_raw("set_config", config)["kick_threshold"] == 8
    for raw in range(-32767, 32768, 7):  # every raw value's own x comes back as itself
        assert to_raw("set_speeds", speeds | {"m1": raw / 32767})["m1"] == raw


_TELEMETRY = "board_ms ax ay az gx gy gz roll pitch yaw odo_x odo_y m1 m2 m3 battery".split() + [
    "dropped",
    "watchdog",
]
