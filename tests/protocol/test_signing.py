"""Signed commands (SPEC.md 7) on both interpreters: forgeries, replays, the counter."""

import hmac

from cobs import cobs
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensegrity.link.codec import (
    COUNTER_MAX,
    EncodeError,
    Signer,
    StreamDecoder,
    decode_frame,
    encode,
    signature_tag,
    verify,
)
from tensegrity_protocol import strategies as ps

KEY = bytes(range(100, 132))
CROSS = settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def test_the_tag_is_the_first_48_bits_of_hmac_sha256_over_header_payload_link_and_counter():
    signer = Signer(KEY, 9)
    frame = encode("set_speeds", 3, signer=signer, m1=0.5, m2=0.0, m3=-0.5, ttl_ms=100)
    packet = cobs.decode(frame[:-1])
    n = packet[4]
    signed_part, trailer = packet[: 5 + n], packet[5 + n : -4]
    assert packet[1] == 0x01 and len(trailer) == 13 and trailer[0] == 9
    counter = int.from_bytes(trailer[1:7], "little")
    expected = hmac.new(KEY, signed_part + trailer[:7], "sha256").digest()[:6]
    assert trailer[7:] == expected == signature_tag(KEY, signed_part + trailer[:7])
    assert counter == signer.last
    msg = decode_frame(frame)
    assert verify(msg, KEY) and not verify(msg, bytes(32))


def test_counters_only_grow_and_end_at_48_bits():
    s = Signer(KEY)
    got = [s.counter() for _ in range(1000)]
    assert all(b > a for a, b in zip(got, got[1:], strict=False))
    floor = s.clock() + 10**9  # read once: the clock goes on between two readings
    assert s.raise_to(floor)
    assert s.counter() > floor
    assert not s.raise_to(s.clock() + 2 * Signer.MAX_AHEAD)  # a forged floor is not taken
    s._last = COUNTER_MAX
    try:
        s.counter()
        raise AssertionError("a counter past 48 bits was given")
    except EncodeError as e:
        assert "new key" in str(e)
    assert KEY.hex() not in repr(Signer(KEY)) and str(KEY) not in repr(Signer(KEY))


@given(ps.frames(direction="h2b", signer=Signer(KEY)), st.data())
def test_no_mutation_of_a_signed_frame_verifies_on_the_host(case, data):
    frame, _ = case
    forged = data.draw(ps.mutations(frame))
    msgs = StreamDecoder().feed(forged)
    original = cobs.decode(frame[:-1])
    for m in msgs:
        if m.signature is not None and verify(m, KEY):
            # the only frame that verifies is the original, byte for byte
            assert cobs.decode(forged[:-1]) == original


@CROSS
@given(ps.frames(direction="h2b", signer=Signer(KEY)), st.data())
def test_no_mutation_of_a_signed_frame_is_accepted_by_the_board(mp_codec, case, data):
    frame, _ = case
    forged = [data.draw(ps.mutations(frame)) for _ in range(5)]
    forged = [f for f in forged if cobs.decode(f[:-1]) != cobs.decode(frame[:-1])]
    verdicts = mp_codec.auth(KEY, b"".join(forged))
    assert "ok" not in verdicts


def test_a_recorded_session_replayed_is_refused_frame_by_frame(mp_codec):
    signer = Signer(KEY)
    session = [encode("get_info", 0, signer=signer)]
    session += [
        encode("set_speeds", i, signer=signer, m1=0.2, m2=0.2, m3=0.2, ttl_ms=500)
        for i in range(1, 40)
    ]
    session += [encode("stop", 40, signer=signer)]
    recorded = b"".join(session)
    # one board Auth sees the session, then the recording again, reordered and repeated
    replay = recorded + b"".join(reversed(session)) + session[5] * 3
    verdicts = mp_codec.auth(KEY, replay)
    assert verdicts[: len(session)] == ["ok"] * len(session)
    assert verdicts[len(session) :] == ["replayed"] * (len(session) + 3)


def test_unsigned_frames_and_other_keys_are_told_apart(mp_codec):
    frames = (
        encode("stop", 1)
        + encode("stop", 2, signer=Signer(bytes(32)))
        + encode("stop", 3, signer=Signer(KEY))
    )
    assert mp_codec.auth(KEY, frames) == ["unsigned", "bad tag", "ok"]


@CROSS
@given(st.binary(max_size=300))
def test_the_firmware_cobs_encoder_is_canonical_as_the_host_one(mp_codec, data):
    assert mp_codec.cobs(data) == cobs.encode(data) + b"\x00"
