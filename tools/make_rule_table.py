"""Write the conformance kit's rule table in docs/protocol.md from its rules (the kit's
registry: each rule, the SPEC.md section that says it, what it needs of the board, and the
mutant firmwares of benchmarks/protocol_mutants.py that it is meant to catch).

    python tools/make_rule_table.py [--check]

--check exits 1 if docs/protocol.md's table is not what this script would write (a test runs
it), so the table cannot drift from the kit.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "protocol.md"
BEGIN = "<!-- RULES from the kit's registry by tools/make_rule_table.py: do not edit by hand -->"
END = "<!-- END RULES -->"


def table() -> str:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from protocol_mutants import MUTANTS, UNOBSERVABLE
    from tensegrity.link.conformance import RULES

    keys = {r.key for r in RULES}
    stray = sorted({m.rule for m in MUTANTS} - keys)
    if stray:
        raise SystemExit(f"mutants aimed at rules the kit does not have: {', '.join(stray)}")
    lines = [
        "| rule | SPEC.md | what it checks (boundary cases first) | needs | mutants aimed at it |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in RULES:
        aimed = [m.name for m in MUTANTS if m.rule == r.key]
        needs = r.needs.replace("+", ", ") or "-"
        lines.append(
            f"| `{r.key}` | {r.section} | {r.says} | {needs} | {'; '.join(aimed) or '-'} |"
        )
    lines += ["", "Not observable through the protocol (no rule, no mutant scored):", ""]
    lines += [f"- {what}: {why}." for what, why in UNOBSERVABLE]
    return "\n".join(lines)


def main() -> int:
    text = DOC.read_text()
    try:
        head, rest = text.split(BEGIN + "\n", 1)
        _, tail = rest.split(END, 1)
    except ValueError:
        print(f"{DOC}: the RULES markers are missing", file=sys.stderr)
        return 1
    new = head + BEGIN + "\n" + table() + "\n" + END + tail
    if "--check" in sys.argv:
        if new != text:
            print(f"{DOC}: the rule table is stale: python tools/make_rule_table.py")
            return 1
        return 0
    DOC.write_text(new)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
