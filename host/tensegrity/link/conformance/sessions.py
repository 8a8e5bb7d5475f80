"""Rules of SPEC.md 4 and 5: sessions, sequence numbers, retries, busy, the time-to-live, the
link-loss stop, and what telemetry says. Times are read on the board's clock (telemetry's
board_ms) where they can be, so that a slow host does not decide a rule."""

from __future__ import annotations

import statistics
import struct
import time

from tensegrity_protocol import schema

from ..codec import encode
from .board import GENTLE, GENTLE_RAW, Board, Late, Violation, answer, show
from .registry import Settings, rule

_HB = 0x03


def _running_span(board: Board, seconds: float, heartbeat_s: float = 0.05, clear: bool = True):
    """Watch telemetry for `seconds` (with heartbeats): the board_ms of the first and last
    frames that showed a motor running, and whether the last frame seen showed one."""
    if clear:
        board.telemetry_log.clear()
    board.pump_until(lambda: False, seconds, heartbeat_s)
    on = [t.raw[0] for t in board.telemetry_log if any(t.raw[12:15])]
    last = bool(board.telemetry_log) and any(board.telemetry_log[-1].raw[12:15])
    return (on[0], on[-1], last) if on else (None, None, last)


def _needs_telemetry(board: Board) -> None:
    if board.motors(0.05) is None:
        raise Violation("no telemetry at the default rate (SPEC.md 4: 50 Hz)")


@rule("seq.retry", "4.2", "a retry (same seq) gets the same answer and is not acted on again")
def retry(board: Board, s: Settings) -> int:
    _needs_telemetry(board)
    board.telemetry_log.clear()
    seq = board.next_seq()
    frame = board.command("set_speeds", seq, m1=GENTLE, m2=0.0, m3=0.0, ttl_ms=300)
    first = board.ask(frame, seq, 0x01)
    if first is None or first.name != "ack":
        raise Violation(f"set_speeds got {show(first)}", frame)
    board.pump_until(lambda: False, 0.2)
    retry = board.command("set_speeds", seq, m1=GENTLE, m2=0.0, m3=0.0, ttl_ms=300)
    again = board.ask(retry, seq, 0x01)
    if again is None or again.name != "ack":
        raise Violation(f"its retry (same seq) got {show(again)}, not ack again", retry)
    start, end, _ = _running_span(board, 0.6, clear=False)
    board.stop()
    if start is None:
        raise Violation("telemetry never showed the motor running")
    # acted on once: it stops 300 ms after it was acted on, not 300 ms after the retry
    if end - start > 300 + 80:
        raise Late(
            f"the motor ran {end - start} ms (board_ms) on a 300-ms time-to-live retried after "
            "200 ms: the retry was acted on again (its time-to-live restarted)",
            retry,
        )
    seq = board.next_seq()
    frame = board.command("reset_odometry", seq)
    for what in ("reset_odometry", "its retry"):
        a = board.ask(board.command("reset_odometry", seq), seq, 0x07)
        if a is None or a.name != "ack":
            raise Violation(f"{what} got {show(a)}, not ack", frame)
    return 3


@rule("seq.window", "4.2", "seq d = 1..127 ahead is new; d = 128..255 is dropped unanswered")
def window(board: Board, s: Settings) -> int:
    n = 0
    for d, new in ((127, True), (1, True), (128, False), (255, False), (200, False)):
        base = board.seq
        seq = (base + d) & 0xFF
        frame = board.command("heartbeat", seq, host_ms=d)
        got = board.answer_to(frame, seq, _HB, 0.3)
        a = answer(got, seq, _HB)
        if new and (a is None or a.name != "ack"):
            raise Violation(f"a heartbeat {d} seqs ahead got {show(a)}, not ack (it is new)", frame)
        if not new:
            if a is not None:
                raise Violation(f"a heartbeat {d} seqs ahead (older) was answered {show(a)}", frame)
            board.seq = base  # it was dropped: the last acted on is still base
        else:
            board.seq = seq
        n += 1
    # get_info is new whatever its seq
    seq = (board.seq - 3) & 0xFF
    frame = encode("get_info", seq, signer=board.signer)
    a = board.ask(frame, seq, 0x04)
    if a is None or a.name != "ack":
        raise Violation(f"a get_info 3 seqs behind got {show(a)}: get_info is new whatever its seq")
    board.seq = seq
    board.heartbeat_after(b"")  # and the commands after it count from its seq
    return n + 2


@rule("seq.nack_retry", "4.2-3", "a retry of a nacked command gets the same nack")
def nack_retry(board: Board, s: Settings) -> int:
    board.gentle(ttl_ms=2000)
    try:
        seq = board.next_seq()
        frame = board.command("calibrate_imu", seq, samples=1)
        first = board.ask(frame, seq, 0x06)
        if first is None or first.name != "nack":
            raise Violation(f"calibrate_imu while a motor runs got {show(first)}, not nack", frame)
        again = board.ask(board.command("calibrate_imu", seq, samples=1), seq, 0x06)
        if again is None or again.name != "nack" or again.raw[2] != first.raw[2]:
            raise Violation(f"its retry got {show(again)}, not the same {show(first)}")
    finally:
        board.stop()
    return 2


@rule("seq.board", "4", "the board numbers the frames it sends one apart, answers and telemetry")
def board_numbering(board: Board, s: Settings) -> int:
    _needs_telemetry(board)
    board.seq_log.clear()
    for _ in range(10):
        board.must_ack("heartbeat", host_ms=0)
        board.drain(0.03)
    steps = [(b - a) & 0xFF for a, b in zip(board.seq_log, board.seq_log[1:], strict=False)]
    # a link may lose a frame now and then (a gap); a board that numbers them otherwise
    # shows it in every step
    if len(steps) < 10 or sum(d == 1 for d in steps) < 0.8 * len(steps):
        raise Violation(
            f"the board's frames came numbered {steps[:12]} apart: each frame it sends takes "
            "the next seq (SPEC.md 4)"
        )
    return len(steps)


@rule("busy", "4", "set_speeds during a calibration is nack 6 and moves nothing")
def busy(board: Board, s: Settings) -> int:
    seq = board.next_seq()
    board.write(board.command("calibrate_imu", seq, samples=200))
    got = board.drain(0.03)
    early = answer(got, seq, 0x06)
    if early is not None and early.name == "nack" and early.raw[2] == schema.ERR_IMU:
        return 0  # no IMU: nothing to be busy with
    # a retry before it is done gets no answer (200 samples: 0.4 s at the fastest, 500 Hz)
    board.write(board.command("calibrate_imu", seq, samples=200))
    got += board.drain(0.1)
    if early is None and answer(got, seq, 0x06) is not None:
        raise Violation(
            f"a retry of calibrate_imu under way was answered {show(answer(got, seq, 6))}"
        )
    a = board.send("set_speeds", m1=GENTLE, m2=0.0, m3=0.0, ttl_ms=300)
    if a is None or a.name != "nack" or a.raw[2] != schema.ERR_BUSY:
        board.stop()
        raise Violation(f"set_speeds during a calibration got {show(a)}, expected nack 6")
    m = board.motors(0.1)
    if m is not None and any(m):
        raise Violation(f"motors at {m} after a refused set_speeds")
    # the calibration's own answer comes (200 samples: 1 s at 200 Hz, 4 s at 50 Hz)
    end = time.monotonic() + 4.5
    done = early
    while done is None and time.monotonic() < end:
        done = answer(board.read(), seq, 0x06)
    if done is None:
        raise Violation("calibrate_imu (200 samples) was never answered within 4.5 s")
    return 3


@rule("ttl", "4", "set_speeds stops by itself after ttl_ms; 0 is the default; a new one replaces")
def ttl(board: Board, s: Settings) -> int:
    _needs_telemetry(board)
    board.gentle(ttl_ms=300)
    start, end, last = _running_span(board, 0.7)
    if start is None:
        raise Violation("telemetry never showed the motor running")
    if last or end - start > 300 + 40:
        board.stop()
        raise Late(f"the motor ran {end - start} ms (board_ms) on a 300-ms time-to-live")
    board.gentle(ttl_ms=0)  # the board's default: 10 s unless configured
    start, end, last = _running_span(board, 0.6)
    board.stop()
    if not last:
        raise Violation("ttl_ms 0 stopped the motor within 0.6 s (0 means the default TTL)")
    board.gentle(ttl_ms=300)
    time.sleep(0.15)
    board.gentle(ttl_ms=600)  # replaces the first: runs past its 300 ms
    start, end, last = _running_span(board, 0.4)
    board.stop()
    if not last:
        raise Violation("a second set_speeds (ttl 600) did not replace the first (ttl 300)")
    return 3


def _silence_stop(board: Board, seconds: float, feed=None, period: float = 0.04):
    """Run gently, then say nothing but `feed()` frames every `period`: the seconds from the
    last acked command's send to the link-loss fault, or None."""
    board.telemetry_log.clear()
    board.gentle(ttl_ms=5000)
    board.faults.clear()
    started = board.last_write  # when its set_speeds left: the board's deadline is later
    next_feed = started
    while time.monotonic() - started < seconds:
        if feed is not None and time.monotonic() >= next_feed:
            next_feed += period
            board.write(feed())
        board.read()
        if any(f.raw[0] == schema.FAULT_LINK_LOST for f in board.faults):
            return time.monotonic() - started
    return None


def _board_span(board: Board) -> int | None:
    """On the board's clock, from the first telemetry that showed the motor running (at or
    after the set_speeds arrived) to the link-loss fault: no more than the deadline."""
    on = [t.raw[0] for t in board.telemetry_log if any(t.raw[12:15])]
    lost = [f.raw[1] for f in board.faults if f.raw[0] == schema.FAULT_LINK_LOST]
    if not on or not lost:
        return None
    return (lost[0] - on[0]) & 0x3FFFFFFF


def _deadline(board: Board, took: float | None, timeout_ms: int) -> None:
    if took is None:
        board.stop()
        raise Late(f"no fault 1 within {timeout_ms + 550} ms of silence while a motor ran")
    span = _board_span(board)
    if span is not None and span > timeout_ms + 5:
        raise Late(
            f"link_timeout_ms {timeout_ms}: the stop came {span} ms (board_ms) after the "
            "motor was seen running"
        )
    if took > (timeout_ms + 150) / 1000:
        raise Late(f"the link-loss stop took {took * 1000:.0f} ms (at most {timeout_ms} + 150)")
    # transit only adds to what the board measures: sooner than the deadline - 10 ms is early
    if took < (timeout_ms - 10) / 1000:
        raise Violation(
            f"the link-loss stop came {took * 1000:.0f} ms after the last command was sent "
            f"(link_timeout_ms {timeout_ms}, at most 10 ms early)"
        )


@rule("link_loss", "4", "silence for link_timeout_ms while a motor runs: motors off, fault 1")
def link_loss(board: Board, s: Settings) -> int:
    _needs_telemetry(board)
    before = board.telemetry.fields()["watchdog"]
    took = _silence_stop(board, 0.8)
    _deadline(board, took, 250)
    # stopped until a new set_speeds: heartbeats (acked) do not start them again
    fault_ms = next(f.raw[1] for f in board.faults if f.raw[0] == schema.FAULT_LINK_LOST)
    _running_span(board, 0.25)
    board.stop()
    grew = (board.telemetry_log[-1].fields()["watchdog"] - before) & 0xFF
    if grew != 1:
        raise Violation(f"one link-loss stop: telemetry's watchdog grew by {grew}, not 1")
    later = [t for t in board.telemetry_log if 0 < (t.raw[0] - fault_ms) & 0x3FFFFFFF < 1 << 29]
    if any(any(t.raw[12:15]) for t in later):
        raise Violation("the motors ran again after the link-loss stop, on heartbeats alone")
    return 3


@rule("link_loss.not_fed", "4", "nacked, stale, malformed or refused frames do not feed it")
def not_fed(board: Board, s: Settings) -> int:
    def nacked():
        return board.packet(0x05, b"\xff" * 9)[0]  # telemetry_hz 65535...: nack 3

    def stale():
        return encode("heartbeat", (board.seq - 10) & 0xFF, signer=board.signer, host_ms=0)

    def malformed():
        return board.packet(_HB, b"\0" * 3)[0]  # a short payload: nack 2

    feeds = [("nacked (range)", nacked), ("stale", stale), ("malformed", malformed)]
    if board.signs:

        def unsigned():
            return encode("heartbeat", board.next_seq(), host_ms=0)

        feeds.append(("unsigned", unsigned))
    for what, feed in feeds:
        took = _silence_stop(board, 0.9, feed)
        board.stop()
        board.session()
        if took is None:
            raise Violation(f"{what} heartbeats every 40 ms kept the motors running past 0.9 s")
    return len(feeds)


@rule("link_loss.timeout", "4, 5", "set_config's link_timeout_ms sets the deadline")
def link_timeout(board: Board, s: Settings) -> int:
    board.no_kick(link_timeout_ms=100)
    took = _silence_stop(board, 0.5)
    board.stop()
    board.session()
    _deadline(board, took, 100)
    return 1


@rule("session", "4", "get_info opens a session: motors stop, set_config's changes end")
def session_rule(board: Board, s: Settings) -> int:
    board.gentle(ttl_ms=3000)
    board.session(kick_off=False)
    m = board.motors(0.1)
    if m is not None and any(m):
        board.stop()
        raise Violation(f"motors at {m} after get_info opened a new session")
    board.no_kick(telemetry_hz=10)
    board.session(kick_off=False)
    period = _period(board, 0.5)
    if period is not None and period > 60:
        raise Violation(f"telemetry every {period:.0f} ms after a new session: still 10 Hz")
    return 2


@rule("session.pending", "4", "the session after a link loss gets the fault 1 it may have missed")
def pending(board: Board, s: Settings) -> int:
    if _silence_stop(board, 0.8) is None:
        board.stop()
        raise Violation("no link-loss stop to tell the next session of")
    board.drain(0.1)
    got = board.session()
    after = (
        got[[m.name for m in got].index("ack") + 1 :] if any(m.name == "ack" for m in got) else []
    )
    after += board.drain(0.2)
    if not any(m.name == "fault" and m.raw[0] == schema.FAULT_LINK_LOST for m in after):
        raise Violation("the session after a link loss got no fault 1 after its ack")
    return 1


def _period(board: Board, seconds: float) -> float | None:
    board.telemetry_log.clear()
    board.drain(seconds)
    t = [m.raw[0] for m in board.telemetry_log]
    if len(t) < 3:
        return None
    return statistics.median(b - a for a, b in zip(t, t[1:], strict=False))


@rule("telemetry.rate", "4, 5", "telemetry comes every 1/telemetry_hz; 0 stops it")
def rate(board: Board, s: Settings) -> int:
    board.no_kick(telemetry_hz=20)
    period = _period(board, 0.5)
    if period is None or not 45 <= period <= 55:
        board.session()
        raise Late(f"telemetry_hz 20: a frame every {period} ms (board_ms), not 50")
    board.no_kick(telemetry_hz=0)
    board.drain(0.1)
    board.telemetry_log.clear()
    board.drain(0.3)
    n = len(board.telemetry_log)
    board.session()
    if n:
        raise Violation(f"telemetry_hz 0: {n} telemetry frames in 0.3 s")
    return 2


def _to_127(r: int) -> int:
    q = (abs(r) * 254 + 32767) // 65534
    return -q if r < 0 else q


def _near_halves() -> list[int]:
    """Raw speeds within GENTLE whose r x 127 / 32767 lies nearest below and nearest above a
    half (where rounding and truncation or half-to-even part), and a few others."""
    frac = {r: (r * 127 % 32767) / 32767 for r in range(1, GENTLE_RAW + 1)}
    below = max((f, r) for r, f in frac.items() if f < 0.5)[1]
    above = min((f, r) for r, f in frac.items() if f >= 0.5)[1]
    return [below, above, GENTLE_RAW, 1, 129, 3225]


@rule("telemetry.motors", "5", "telemetry gives each motor's speed as SPEC.md 5 rounds it")
def motors_rounding(board: Board, s: Settings) -> int:
    _needs_telemetry(board)
    n = 0
    for r in _near_halves():
        for sign in (1, -1):
            raw = {"m1": sign * r, "m2": 0, "m3": -sign * r, "ttl_ms": 500}
            seq = board.next_seq()
            board.telemetry_log.clear()
            a = board.ask(board.raw_command("set_speeds", raw, seq), seq, 0x01)
            if a is None or a.name != "ack":
                raise Violation(f"set_speeds raw {sign * r} got {show(a)}")
            # the telemetry right after the ack: a later one may follow a link-loss stop, if
            # this host was slow to send the next command
            t = board.telemetry_after(a)
            got = None if t is None else (t.raw[12], t.raw[13], t.raw[14])
            want = (_to_127(sign * r), 0, _to_127(-sign * r))
            if got is not None and got != want:
                board.stop()
                raise Violation(
                    f"set_speeds raw m1 {sign * r}, m3 {-sign * r}: telemetry says {got[0]}, "
                    f"{got[2]}; SPEC.md 5 gives {want[0]}, {want[2]}"
                )
            n += 1
    board.stop()
    return n


@rule("telemetry.dropped", "3, 5", "dropped counts every frame dropped unanswered, once each")
def dropped(board: Board, s: Settings) -> int:
    _needs_telemetry(board)
    board.drain(0.1)
    before = board.telemetry.fields()["dropped"]
    # an oversize run sent in pieces is one oversize (the count does not depend on how it comes)
    for _ in range(4):
        board.write(b"\x01" * 100)
        board.drain(0.02)
    board.heartbeat_after(b"\x00")
    board.drain(0.1)
    board.motors(0.05)
    grew = (board.telemetry.fields()["dropped"] - before) & 0xFF
    if grew != 1:
        raise Violation(f"a 400-byte run in four pieces: dropped grew by {grew}, not 1")
    before = board.telemetry.fields()["dropped"]
    hb, _ = board.packet(_HB, struct.pack("<I", 3), sign=False)
    bad = bytearray(hb)
    bad[3] ^= 0x10  # inside the packet: the CRC no longer matches
    damaged = bytes(bad) * 5 + b"\x01\x00" + b"\x05\x00" + b"\x01" * 300 + b"\x00"
    board.heartbeat_after(damaged)
    board.drain(0.1)
    board.motors(0.05)
    now = board.telemetry.fields()["dropped"]
    grew = (now - before) & 0xFF
    if grew != 8:
        raise Violation(
            f"5 bad CRCs, a short packet, a framing error and an oversize run: dropped grew by "
            f"{grew}, not 8",
            damaged,
        )
    # what is not dropped unanswered is not counted: nacked frames, idle delimiters, a stale
    # seq (dropped by the seq rules, not the decoder)
    before = now
    unknown, seq = board.packet(0x7F, b"")
    if show(board.ask(unknown, seq, 0x7F)) != "nack 1":
        raise Violation("an unknown message id was not answered nack 1", unknown)
    other, seq = board.packet(_HB, struct.pack("<I", 4), version=2)
    if show(board.ask(other, seq, _HB)) != "nack 4":
        raise Violation("wire version 2 was not answered nack 4", other)
    stale = encode("heartbeat", (board.seq - 20) & 0xFF, signer=board.signer, host_ms=0)
    board.heartbeat_after(b"\x00" * 20 + stale + b"\x00" * 5)
    board.drain(0.1)
    board.motors(0.05)
    grew = (board.telemetry.fields()["dropped"] - before) & 0xFF
    if grew:
        raise Violation(
            f"a nack 1, a nack 4, 25 idle delimiters and a stale seq: dropped grew by {grew}, "
            "not 0 (it counts frames dropped unanswered by the decoder)"
        )
    return 13
