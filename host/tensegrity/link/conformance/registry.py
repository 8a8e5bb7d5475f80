"""The kit's rules, in the order they run: each a statement of SPEC.md, where the spec says it,
what the rule needs of the board (a key, a way to reboot it, a TCP link), and the check. The
table in docs/protocol.md is this list (tools/make_rule_table.py writes it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .board import Board, Violation


@dataclass(frozen=True)
class Settings:
    """How hard the kit tries: generated cases per property rule, the seed of hypothesis
    (None: derandomized, the same cases every run), and how to reboot the board, and how."""

    examples: int = 25
    seed: int | None = None
    reboot: Callable[[], None] | None = None
    #: what `reboot` does (SPEC.md 4 says what a session is then told): "power" (a power
    #: cycle: nothing), "reset" (machine.reset(), as mpremote reset does: fault 9 with the
    #: cause, or fault 2 on an RP2040), or None (not said: only what no reboot may be told)
    reboot_kind: str | None = None


@dataclass(frozen=True)
class Rule:
    key: str
    section: str
    says: str
    run: Callable[[Board, Settings], int]
    #: what the board must offer: "key" (it signs and the kit has its key), "no key",
    #: "reboot" (a way to reboot it), "tcp" (a socket:// URL), joined with "+"
    needs: str = ""

    @property
    def name(self) -> str:
        return f"{self.key}: {self.says}"


RULES: list[Rule] = []


def rule(key: str, section: str, says: str, needs: str = ""):
    """Register a rule (in the order of registration, which is the order they run)."""

    def add(fn: Callable[[Board, Settings], int]):
        RULES.append(Rule(key, section, says, fn, needs))
        return fn

    return add


def given_frames(board: Board, strategy, check, s: Settings) -> int:
    """Run check(board, drawn) as a hypothesis property; on failure, raise the Violation of
    the shrunk example."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as seed_of

    failing: list[Violation] = []

    @settings(
        max_examples=s.examples,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.generate, Phase.shrink],
        derandomize=s.seed is None,
    )
    @given(strategy)
    def prop(drawn):
        try:
            check(board, drawn)
        except Violation as v:
            failing.append(v)
            raise

    if s.seed is not None:
        prop = seed_of(s.seed)(prop)
    try:
        prop()
    except Violation:
        raise failing[-1] from None  # the last failure hypothesis ran is the shrunk one
    return s.examples
