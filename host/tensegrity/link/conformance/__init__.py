"""`tensegrity protocol check`: a live board against protocol/SPEC.md, rule by rule.

Any implementation at a pyserial URL (this firmware on a board or on the unix port, another
firmware in C, a simulated board). Each rule of SPEC.md (registry.RULES, the table in
docs/protocol.md) first tries the boundary cases that break it, then hypothesis explores; a
rule that fails is reported with what the board did and the smallest frame hypothesis shrank
the failure to, and a rule that meets an error it did not expect fails with the frames it
exchanged; either way the next rule runs. Rules that need a key, a TCP link or a way to reboot
the board are listed as not run without them. Motors are driven at most at GENTLE of full
speed, and stopped after every rule and at the end.

Needs hypothesis (pip install hypothesis, or the package's `test` extra).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from tensegrity_protocol import schema

from ..codec import SCHEMA_HASH, Signer, encode
from . import framing, sessions, signing, tcp  # noqa: F401 - they register their rules, in order
from .board import GENTLE, Board, Late, Violation, answer, show
from .registry import RULES, Rule, Settings, rule

__all__ = ["GENTLE", "LATE_TRIES", "RULES", "Result", "Rule", "Settings", "Violation", "check"]

#: how often a rule whose board missed a time (Late) is run before it fails: a board
#: interrupted once is on time when measured again, a late board is late every time
LATE_TRIES = 3


@dataclass
class Result:
    rule: str
    passed: bool
    detail: str = ""
    frame: bytes | None = None
    examples: int = 0
    not_run: bool = False
    exchanged: str = ""
    seconds: float = 0.0
    #: the times the board was late before the attempt that passed (see LATE_TRIES)
    late: list[str] = field(default_factory=list)

    def line(self) -> str:
        if self.not_run:
            return f"NOT RUN  {self.rule}: {self.detail}"
        if self.passed:
            text = f"PASS  {self.rule}" + (f" ({self.examples} cases)" if self.examples else "")
            for miss in self.late:
                text += f"\n      late once, then on time when measured again: {miss}"
            return text
        text = f"FAIL  {self.rule}: {self.detail}"
        if self.frame is not None:
            text += f"\n      smallest failing frame: {self.frame.hex(' ')}"
        if self.exchanged:
            text += "\n      the last frames exchanged:\n" + self.exchanged
        return text


def _session(board: Board, s: Settings) -> int:
    """get_info is answered info, identity, then ack; the board's table is this host's. A
    board that takes signed commands only is signed for with the key given, else with the one
    this laptop holds for its id."""
    deadline = time.monotonic() + 5.0  # a board that was just reset may still be starting
    learnt = 0
    while True:
        seq = board.next_seq()
        frame = encode("get_info", seq, signer=board.signer)
        got = board.answer_to(frame, seq, 0x04)
        a = answer(got, seq, 0x04)
        if a is None and time.monotonic() < deadline:
            continue
        if a is not None and a.name == "ack" and not any(m.name == "info" for m in got):
            if time.monotonic() < deadline:
                continue  # its info was lost on the way (boot text on the line): again
        if learnt < 2 and _learn_key(board, got, a):
            learnt += 1
            continue
        break
    if a is None:
        raise Violation("get_info got no answer", frame)
    # up to this get_info's answer, without a late answer to an earlier try (a loaded laptop
    # gave up on it and asked again): the order is the board's for this one
    upto = got[: got.index(a) + 1]
    names = [m.name for m in upto if m.name in ("info", "identity") or m is a]
    if a.name == "nack":
        raise Violation(f"get_info was refused ({show(a)}): {_auth_hint(board, got)}", frame)
    shown = [m.name for m in got if m.name in ("info", "identity") or m is a]
    infos = [m for m in upto if m.name == "info"]
    if not infos:
        raise Violation(f"get_info was answered {shown}, not info before ack", frame)
    board.info = infos[-1].fields()
    if board.info["protocol"] != schema.VERSION:
        raise Violation(f"info says protocol {board.info['protocol']}, expected {schema.VERSION}")
    ids = [m for m in got if m.name == "identity"]
    if ids:
        board.identity = ids[-1].fields()
        if "identity" not in names or names.index("identity") < names.index("info"):
            raise Violation(f"get_info was answered {shown}, not info, identity, ack", frame)
        minor = board.identity["protocol_minor"]
        if minor != schema.PROTOCOL_MINOR:
            raise Violation(
                f"identity says revision {schema.VERSION}.{minor}; this kit checks "
                f"{schema.VERSION}.{schema.PROTOCOL_MINOR}, the revision of its SPEC.md"
            )
        if board.signer is None and board.identity["signing"] != 0:
            raise Violation("the board took an unsigned get_info but says signing 1 in identity")
        if board.identity["schema_hash"] != SCHEMA_HASH:
            raise Violation(
                f"the board's schema hash is {board.identity['schema_hash']:#010x}, SPEC.md "
                f"gives {SCHEMA_HASH:#010x}"
            )
    return 1


rule("session.open", "4, 5, 6", "get_info is answered info, identity, ack; the same schema")(
    _session
)
RULES.insert(0, RULES.pop())  # it runs first: nothing else can be tested without a session


def _learn_key(board: Board, got, a) -> bool:
    """After a get_info refused with nack 9: whether to try again (a key or floor learnt)."""
    if a is None or a.name != "nack" or a.raw[2] != schema.ERR_AUTH:
        return False
    ids = [m.fields() for m in got if m.name == "identity"]
    infos = [m.fields() for m in got if m.name == "info"]
    if not ids or not infos:
        return False
    floor = int(ids[-1]["counter_floor"])
    if board.signer is None:
        from .. import keys

        key = keys.load_key(int(infos[-1]["board_id"]))
        if key is None:
            return False
        board.signer = Signer(key, link_id=2)
        board.key_source = str(keys.key_path(int(infos[-1]["board_id"])))
    elif board.signer.last > floor:
        return False  # not a floor ahead of our clock: the key is wrong
    return board.signer.raise_to(floor)


def _auth_hint(board: Board, got) -> str:
    ids = [m.fields() for m in got if m.name == "identity"]
    if ids and ids[-1]["signing"] and board.signer is None:
        return "the board takes signed commands only, and no key for it was given or found"
    if board.signer is not None:
        return "the key is not the board's"
    return "see SPEC.md 4"


def _missing(r: Rule, board: Board, s: Settings) -> str | None:
    for need in filter(None, r.needs.split("+")):
        if need == "key" and board.signer is None:
            return "needs the board's key (a board that signs)"
        if need == "reboot" and s.reboot is None:
            return "needs a way to reboot the board (--reboot COMMAND)"
        if need == "no key" and board.signer is not None:
            return "needs a board without a key"
        if need == "tcp" and not board.tcp:
            return "needs a TCP link (socket://HOST:PORT)"
    return None


def check(
    url: str,
    key: bytes | None = None,
    examples: int = 25,
    baudrate: int = 115200,
    reboot: Callable[[], None] | None = None,
    seed: int | None = None,
    only: Callable[[Rule], bool] | None = None,
    reboot_kind: str | None = None,
) -> Iterator[Result]:
    """Run the rules against the board at `url`, yielding one Result per rule. `reboot`
    reboots the board (the rules that need one are not run without it); `seed` varies the
    cases hypothesis draws (None: the same every run); `only` picks rules; `reboot_kind`
    says what `reboot` does ("power" or "reset", Settings), so that the restart's fault is
    checked exactly."""
    if reboot_kind not in (None, "power", "reset"):
        raise ValueError(f"reboot_kind is 'power', 'reset' or None, not {reboot_kind!r}")
    settings = Settings(examples, seed, reboot, reboot_kind)
    signer = None if key is None else Signer(key, link_id=2)
    board = Board(url, signer, baudrate)
    try:
        for r in RULES:
            if only is not None and r is not RULES[0] and not only(r):
                continue
            missing = _missing(r, board, settings)
            if missing is not None:
                yield Result(r.name, True, missing, not_run=True)
                continue
            t = time.monotonic()
            late: list[str] = []
            while True:
                board.exchange_log.clear()
                try:
                    n = r.run(board, settings)
                    result = Result(r.name, True, examples=n if n > 1 else 0, late=late)
                except Late as v:
                    late.append(str(v))
                    if len(late) < LATE_TRIES:
                        _settle(board)
                        continue  # once is an interruption; every time is a late board
                    result = Result(r.name, False, "; again: ".join(late), v.frame)
                except Violation as v:
                    result = Result(r.name, False, str(v), v.frame)
                except Exception as e:  # noqa: BLE001 - a rule's surprise is that rule's failure
                    result = Result(
                        r.name,
                        False,
                        f"unexpected {type(e).__name__}: {e}",
                        exchanged=board.log_text(),
                    )
                break
            result.seconds = time.monotonic() - t
            yield result
            if r is RULES[0] and not result.passed:
                return  # nothing else can be tested without a session
            _settle(board)
    finally:
        try:
            board.stop()
        except OSError:
            pass  # the link is gone: the board's own link-loss rule stops its motors
        finally:
            board.close()


def _settle(board: Board) -> None:
    """Between rules: motors off, a new session (the defaults back), faults forgotten."""
    try:
        board.stop()
        board.session()
    except (Violation, OSError):
        pass  # the next rule will say what is wrong
    board.faults.clear()
