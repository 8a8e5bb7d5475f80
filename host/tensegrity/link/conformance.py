"""`tensegrity protocol check`: property tests of a live board against protocol/SPEC.md.

Any implementation at a pyserial URL (this firmware on a board or on the unix port, another
firmware in C, a simulated board): each rule is a hypothesis property over generated frames,
run against the board; a rule that fails is reported with the smallest frame hypothesis shrank
its failure to. Motors are driven at most at GENTLE of full speed, and stopped at the end.

Needs hypothesis (pip install hypothesis, or the package's `conformance` extra).

One idea, and it reads better whole: the rules of SPEC.md in the spec's order, each a property,
sharing one session with the board and the helpers that frame, send and wait; split, a rule
would sit away from the helpers it is written in.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import serial
from tensegrity_protocol import schema

from .codec import SCHEMA_HASH, Message, Signer, StreamDecoder, encode, encode_raw

GENTLE = 0.2  # the fastest any rule drives a motor, of full speed
ANSWER_S = 0.5  # how long a rule waits for an answer the spec says must come


class Violation(AssertionError):
    """The board broke a rule; `frame` is what it was sent."""

    def __init__(self, message: str, frame: bytes | None = None) -> None:
        super().__init__(message)
        self.frame = frame


@dataclass
class Result:
    rule: str
    passed: bool
    detail: str = ""
    frame: bytes | None = None
    examples: int = 0

    def line(self) -> str:
        if self.passed and self.detail:
            return f"SKIP  {self.rule}: {self.detail}"
        if self.passed:
            return f"PASS  {self.rule}" + (f" ({self.examples} cases)" if self.examples else "")
        text = f"FAIL  {self.rule}: {self.detail}"
        if self.frame is not None:
            text += f"\n      smallest failing frame: {self.frame.hex(' ')}"
        return text


@dataclass
class Board:
    """The board under test: a port, a decoder, this checker's seq and signer."""

    url: str
    signer: Signer | None = None
    baudrate: int = 115200
    seq: int = 0
    telemetry: Message | None = None
    faults: list[Message] = field(default_factory=list)
    identity: dict | None = None
    info: dict | None = None
    key_source: str | None = None

    def __post_init__(self) -> None:
        self.port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.01)
        self.decoder = StreamDecoder()
        self.port.write(b"\x00")

    def close(self) -> None:
        self.port.close()

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def command(self, name: str, seq: int | None = None, signed: bool = True, **values) -> bytes:
        """A frame of a command (signed when this checker has a key and `signed`)."""
        s = self.next_seq() if seq is None else seq
        return encode(name, s, signer=self.signer if signed else None, **values)

    def read(self) -> list[Message]:
        data = self.port.read(4096)
        msgs = self.decoder.feed(data) if data else []
        out = []
        for m in msgs:
            if m.name == "telemetry":
                self.telemetry = m
            elif m.name == "fault":
                self.faults.append(m)
                out.append(m)
            else:
                out.append(m)
        return out

    def exchange(
        self, data: bytes, until: Callable[[list[Message]], bool], seconds: float = ANSWER_S
    ) -> list[Message]:
        """Send data; what the board says until `until(messages)` or `seconds`."""
        self.port.write(data)
        got: list[Message] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            got += self.read()
            if until(got):
                break
        return got

    def answer_to(self, frame: bytes, seq: int, msg_id: int) -> list[Message]:
        """Send a frame; the messages up to its answer (ack or nack for seq and msg_id)."""
        return self.exchange(frame, lambda ms: _answer(ms, seq, msg_id) is not None)

    def heartbeat_after(self, data: bytes) -> list[Message]:
        """Send data, then a heartbeat; what came before the heartbeat's answer (which the
        board must give: it handles frames in order)."""
        seq = self.next_seq()
        hb = encode("heartbeat", seq, signer=self.signer, host_ms=0)
        got = self.exchange(data + hb, lambda ms: _answer(ms, seq, 0x03) is not None)
        answer = _answer(got, seq, 0x03)
        if answer is None or answer.name != "ack":
            raise Violation(
                f"a valid heartbeat after it got {_show(answer)}, not an ack", data or None
            )
        return got[: got.index(answer)]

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


def _answer(msgs: list[Message], seq: int, msg_id: int) -> Message | None:
    for m in msgs:
        if m.name in ("ack", "nack") and m.raw[0] == seq and m.raw[1] == msg_id:
            return m
    return None


def _show(m: Message | None) -> str:
    if m is None:
        return "no answer"
    if m.name == "nack":
        return f"nack {m.raw[2]}"
    return m.name


# the rules ----------------------------------------------------------------------------------

Rule = Callable[[Board], int]


def _given_frames(board: Board, strategy, check, examples: int) -> int:
    """Run check(board, drawn) as a hypothesis property; on failure, raise the Violation of
    the shrunk example."""
    from hypothesis import HealthCheck, Phase, given, settings

    failing: list[Violation] = []

    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.generate, Phase.shrink],
        derandomize=True,
    )
    @given(strategy)
    def prop(drawn):
        try:
            check(board, drawn)
        except Violation as v:
            failing.append(v)
            raise

    try:
        prop()
    except Violation:
        raise failing[-1] from None  # the last failure hypothesis ran is the shrunk one
    return examples


def rule_session(board: Board, examples: int) -> int:
    """get_info is answered info, identity, then ack; the board's table is this host's. A
    board that takes signed commands only is signed for with the key given, else with the one
    this laptop holds for its id."""
    deadline = time.monotonic() + 5.0  # a board that was just reset may still be starting
    learnt = 0
    while True:
        seq = board.next_seq()
        frame = encode("get_info", seq, signer=board.signer)
        got = board.answer_to(frame, seq, 0x04)
        answer = _answer(got, seq, 0x04)
        if answer is None and time.monotonic() < deadline:
            continue
        lost_info = answer is not None and answer.name == "ack"
        if lost_info and not any(m.name == "info" for m in got) and time.monotonic() < deadline:
            continue  # its info was lost on the way (boot text on the line): again
        if learnt < 2 and _learn_key(board, got, answer):
            learnt += 1
            continue
        break
    names = [m.name for m in got if m.name in ("info", "identity", "ack", "nack")]
    if answer is None:
        raise Violation("get_info got no answer", frame)
    if answer.name == "nack":
        raise Violation(f"get_info was refused ({_show(answer)}): {_auth_hint(board, got)}", frame)
    infos = [m for m in got if m.name == "info"]
    if not infos or names.index("info") > names.index("ack"):
        raise Violation(f"get_info was answered {names}, not info before ack", frame)
    board.info = infos[-1].fields()
    if board.info["protocol"] != schema.VERSION:
        raise Violation(f"info says protocol {board.info['protocol']}, expected {schema.VERSION}")
    ids = [m for m in got if m.name == "identity"]
    if ids:
        board.identity = ids[-1].fields()
        if names.index("identity") > names.index("ack"):
            raise Violation(f"identity came after the ack: {names}", frame)
        if board.identity["schema_hash"] != SCHEMA_HASH:
            raise Violation(
                f"the board's schema hash is {board.identity['schema_hash']:#010x}, SPEC.md 1.1 "
                f"gives {SCHEMA_HASH:#010x}"
            )
    return 1


def _learn_key(board: Board, got: list[Message], answer: Message | None) -> bool:
    """After a get_info refused with nack 9: whether to try again (a key or floor learnt)."""
    if answer is None or answer.name != "nack" or answer.raw[2] != schema.ERR_AUTH:
        return False
    ids = [m.fields() for m in got if m.name == "identity"]
    infos = [m.fields() for m in got if m.name == "info"]
    if not ids or not infos:
        return False
    floor = int(ids[-1]["counter_floor"])
    if board.signer is None:
        from . import keys

        key = keys.load_key(int(infos[-1]["board_id"]))
        if key is None:
            return False
        board.signer = Signer(key, link_id=2)
        board.key_source = str(keys.key_path(int(infos[-1]["board_id"])))
    elif board.signer.last > floor:
        return False  # not a floor ahead of our clock: the key is wrong
    return board.signer.raise_to(floor)


def _auth_hint(board: Board, got: list[Message]) -> str:
    ids = [m.fields() for m in got if m.name == "identity"]
    if ids and ids[-1]["signing"] and board.signer is None:
        return "the board takes signed commands only, and no key for it was given or found"
    if board.signer is not None:
        return "the key is not the board's"
    return "see SPEC.md 4"


def rule_resync(board: Board, examples: int) -> int:
    """Garbage, cut frames and idle delimiters cost only the frame they touch."""
    from hypothesis import strategies as st

    def check(b: Board, garbage: bytes) -> None:
        b.heartbeat_after(garbage + b"\x00\x00")

    return _given_frames(board, st.binary(max_size=300), check, examples)


def rule_crc(board: Board, examples: int) -> int:
    """A command with any byte changed (CRC not made good) is dropped: no answer, no act."""
    from hypothesis import strategies as st
    from tensegrity_protocol import strategies as ps

    def check(b: Board, drawn) -> None:
        (frame, case), i, x = drawn
        from cobs import cobs

        packet = bytearray(cobs.decode(frame[:-1]))
        packet[i % len(packet)] ^= x
        bad = cobs.encode(bytes(packet)) + b"\x00"
        before = b.heartbeat_after(bad)
        answered = [m for m in before if m.name in ("ack", "nack", "info")]
        if answered:
            raise Violation(f"a frame with a bad CRC was answered {_show(answered[0])}", bad)

    strategy = st.tuples(
        ps.frames(names=("heartbeat", "reset_odometry", "get_info")),
        st.integers(0, 400),
        st.integers(1, 255),
    )
    return _given_frames(board, strategy, check, examples)


def rule_refusals(board: Board, examples: int) -> int:
    """Every malformed command is refused with the nack SPEC.md 3 names, its seq and id."""
    from tensegrity_protocol import strategies as ps

    def check(b: Board, drawn) -> None:
        frame, counter, error = drawn
        if error is None:  # a CRC case: covered by rule_crc
            return
        from cobs import cobs

        packet = cobs.decode(frame[:-1])
        seq, msg_id = packet[2], packet[3]
        got = b.answer_to(frame, seq, msg_id)
        answer = _answer(got, seq, msg_id)
        if answer is None or answer.name != "nack" or answer.raw[2] != error:
            raise Violation(
                f"a frame the spec drops as {counter} got {_show(answer)}, expected nack {error}",
                frame,
            )

    return _given_frames(board, ps.malformed_frames("h2b"), check, examples)


def rule_board_messages(board: Board, examples: int) -> int:
    """A board-to-host message id sent to the board is refused with nack 1."""
    seq = board.next_seq()
    frame = encode("ack", seq, signer=board.signer, acked_seq=0, acked_id=1)
    answer = _answer(board.answer_to(frame, seq, 0x80), seq, 0x80)
    if answer is None or answer.name != "nack" or answer.raw[2] != schema.ERR_UNKNOWN_MSG:
        raise Violation(f"an ack sent to the board got {_show(answer)}, expected nack 1", frame)
    return 1


def rule_seq(board: Board, examples: int) -> int:
    """A retry gets the same answer and is not acted on again; an older seq is dropped."""
    seq = board.next_seq()
    frame = encode("reset_odometry", seq, signer=board.signer)
    first = _answer(board.answer_to(frame, seq, 0x07), seq, 0x07)
    if first is None or first.name != "ack":
        raise Violation(f"reset_odometry got {_show(first)}", frame)
    retry = encode("reset_odometry", seq, signer=board.signer)  # signed anew, same seq
    again = _answer(board.answer_to(retry, seq, 0x07), seq, 0x07)
    if again is None or again.name != "ack":
        raise Violation(f"its retry (same seq) got {_show(again)}, not ack again", retry)
    stale_seq = (seq - 5) & 0xFF
    stale = encode("heartbeat", stale_seq, signer=board.signer, host_ms=1)
    before = board.heartbeat_after(stale)
    if _answer(before, stale_seq, 0x03) is not None:
        raise Violation("a command 5 seqs older than the last was answered, not dropped", stale)
    return 3


def rule_nack_retry(board: Board, examples: int) -> int:
    """A retry of a nacked command gets the same nack (calibrate_imu while a motor runs: busy,
    or IMU error on a board without one)."""
    _gentle(board, ttl_ms=2000)
    try:
        seq = board.next_seq()
        frame = encode("calibrate_imu", seq, signer=board.signer, samples=1)
        first = _answer(board.answer_to(frame, seq, 0x06), seq, 0x06)
        if first is None or first.name != "nack":
            raise Violation(f"calibrate_imu while a motor runs got {_show(first)}, not nack", frame)
        retry = encode("calibrate_imu", seq, signer=board.signer, samples=1)
        again = _answer(board.answer_to(retry, seq, 0x06), seq, 0x06)
        if again is None or again.name != "nack" or again.raw[2] != first.raw[2]:
            raise Violation(f"its retry got {_show(again)}, not the same {_show(first)}", retry)
    finally:
        _stop(board)
    return 2


def _gentle(board: Board, ttl_ms: int) -> None:
    seq = board.next_seq()
    frame = encode(
        "set_speeds", seq, signer=board.signer, m1=GENTLE, m2=0.0, m3=-GENTLE, ttl_ms=ttl_ms
    )
    answer = _answer(board.answer_to(frame, seq, 0x01), seq, 0x01)
    if answer is None or answer.name != "ack":
        raise Violation(f"a gentle set_speeds got {_show(answer)}", frame)


def _stop(board: Board) -> None:
    seq = board.next_seq()
    board.answer_to(encode("stop", seq, signer=board.signer), seq, 0x02)


def rule_ttl(board: Board, examples: int) -> int:
    """A set_speeds stops by itself after its ttl_ms, heartbeats or not."""
    _gentle(board, ttl_ms=300)
    end = time.monotonic() + 0.7
    while time.monotonic() < end:
        board.heartbeat_after(b"")
        time.sleep(0.05)
    m = board.motors()
    _stop(board)
    if m is None:
        return 0  # no telemetry to see the motors by: the link-loss rule checks the fault
    if any(m):
        raise Violation(f"motors still at {m} 0.4 s after a 300-ms time-to-live")
    return 1


def rule_link_loss(board: Board, examples: int) -> int:
    """With no acked command for link_timeout_ms while a motor runs: motors off, fault 1."""
    _gentle(board, ttl_ms=5000)
    board.faults.clear()
    started = time.monotonic()
    while time.monotonic() - started < 0.6 and not board.faults:
        board.read()
    took = time.monotonic() - started
    lost = [f for f in board.faults if f.raw[0] == schema.FAULT_LINK_LOST]
    if not lost:
        _stop(board)
        raise Violation("no fault 1 within 0.6 s of silence while a motor ran")
    m = board.motors()
    _stop(board)
    if m is not None and any(m):
        raise Violation(f"motors at {m} after the link-loss fault")
    if took > 0.25 + 0.15:
        raise Violation(f"the link-loss stop took {took * 1000:.0f} ms (at most 250 + 150)")
    return 1


def rule_signing(board: Board, examples: int) -> int:
    """Signed: unsigned, wrongly signed, mutated and replayed commands get nack 9 and move
    nothing; a fresh signed command is acked."""
    from hypothesis import strategies as st
    from tensegrity_protocol import strategies as ps

    if board.signer is None:
        raise Violation("no key given (--key)")
    if board.identity is not None and not board.identity["signing"]:
        raise Violation("the board says it takes unsigned commands (identity signing 0)")
    seq = board.next_seq()
    unsigned = encode("set_speeds", seq, m1=GENTLE, m2=0.0, m3=0.0, ttl_ms=300)
    answer = _answer(board.answer_to(unsigned, seq, 0x01), seq, 0x01)
    if answer is None or answer.name != "nack" or answer.raw[2] != schema.ERR_AUTH:
        raise Violation(f"an unsigned set_speeds got {_show(answer)}, expected nack 9", unsigned)
    seq = board.next_seq()
    good = encode("heartbeat", seq, signer=board.signer, host_ms=2)
    if _show(_answer(board.answer_to(good, seq, 0x03), seq, 0x03)) != "ack":
        raise Violation("a signed heartbeat was not acked", good)
    replay = _answer(board.answer_to(good, seq, 0x03), seq, 0x03)
    if replay is None or replay.name != "nack" or replay.raw[2] != schema.ERR_AUTH:
        raise Violation(f"the same signed frame again got {_show(replay)}, expected nack 9", good)

    def check(b: Board, drawn) -> None:
        frame, mutated = drawn
        if mutated == frame:
            return
        before = b.heartbeat_after(mutated)
        acks = [m for m in before if m.name == "ack"]
        if acks:
            raise Violation("a mutated signed frame was acked", mutated)

    gentle = st.integers(-int(GENTLE * 32767), int(GENTLE * 32767))
    signed = st.builds(
        lambda seq, m1, m2, m3, ttl: encode_raw(
            "set_speeds",
            seq,
            {"m1": m1, "m2": m2, "m3": m3, "ttl_ms": ttl},
            signer=board.signer,
        ),
        st.integers(0, 255),
        gentle,
        gentle,
        gentle,
        st.integers(1, 300),
    )
    strategy = signed.flatmap(lambda f: st.tuples(st.just(f), ps.mutations(f)))
    return 3 + _given_frames(board, strategy, check, examples)


RULES: list[tuple[str, Rule]] = [
    ("session: get_info answered info, identity, ack; same schema", rule_session),
    ("framing: garbage and idle delimiters cost only what they touch", rule_resync),
    ("crc: a damaged frame is dropped unanswered", rule_crc),
    ("refusals: version 4, flags 5, unknown 1, length 2, range 3", rule_refusals),
    ("refusals: a board-to-host message sent to the board is nack 1", rule_board_messages),
    ("seq: retries answered again, not acted on; older seqs dropped", rule_seq),
    ("seq: a retry of a nacked command gets the same nack", rule_nack_retry),
    ("time-to-live: set_speeds stops by itself", rule_ttl),
    ("link loss: silence stops the motors and says fault 1", rule_link_loss),
]
SIGNING_RULE = ("signing: only fresh commands signed with the key are taken", rule_signing)


def check(
    url: str, key: bytes | None = None, examples: int = 25, baudrate: int = 115200
) -> Iterator[Result]:
    """Run every rule against the board at `url`, yielding one Result per rule."""
    signer = None if key is None else Signer(key, link_id=2)
    board = Board(url, signer, baudrate)
    try:
        rules = [*RULES, SIGNING_RULE]
        for name, rule in rules:
            if rule is rule_signing and board.signer is None:
                yield Result(name, True, "skipped: the board takes unsigned commands")
                continue
            try:
                n = rule(board, examples)
                yield Result(name, True, examples=n if n > 1 else 0)
            except Violation as v:
                yield Result(name, False, str(v), v.frame)
                if rule is rule_session:
                    return  # nothing else can be tested without a session
    finally:
        try:
            _stop(board)
        finally:
            board.close()
