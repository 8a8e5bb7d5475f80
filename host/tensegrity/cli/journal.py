"""tensegrity journal: check or repair a run directory's trials.jsonl."""

from __future__ import annotations

import argparse

from .args import Parser, path_arg


def add_parser(sub) -> None:
    jr = sub.add_parser("journal", help="check or repair a run directory's trials.jsonl")
    jsub = jr.add_subparsers(
        dest="journal_command", required=True, parser_class=Parser, metavar="JOURNALCOMMAND"
    )
    check = jsub.add_parser("check", help="list every problem; exit 1 if there is one")
    check.add_argument("dir", type=path_arg, metavar="DIR", help="the run directory")
    repair = jsub.add_parser(
        "repair",
        help="keep every valid trial, set bad lines aside in trials.rejected.jsonl",
    )
    repair.add_argument("dir", type=path_arg, metavar="DIR", help="the run directory")
    jr.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from .. import journal

    if args.journal_command == "check":
        problems = journal.check(args.dir)
        for p in problems:
            print(f"{args.dir}: {p}")
        if problems:
            print(
                f"{len(problems)} problem(s); `tensegrity journal repair {args.dir}` keeps every "
                "valid trial and sets the rest aside"
            )
            return 1
        print(f"{args.dir}: no problems")
        return 0
    report = journal.repair(args.dir)
    if report.backup is None:
        print(f"{args.dir}: nothing to repair ({report.kept} trials)")
    else:
        print(
            f"{args.dir}: kept {report.kept} trials ({report.renumbered} renumbered), set "
            f"{report.rejected} line(s) aside in {journal.REJECTED_FILE}; the original is "
            f"{report.backup.name}"
        )
    return 0
