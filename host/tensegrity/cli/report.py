"""tensegrity report: a campaign's tables and figures, Markdown and HTML."""

from __future__ import annotations

import argparse

from .args import path_arg
from .output import say
from .signals import sigint_deferred


def add_parser(sub) -> None:
    rep = sub.add_parser("report", help="write a campaign's figures and report (Markdown, HTML)")
    rep.add_argument("dir", type=path_arg, metavar="DIR", help="the campaign directory")
    rep.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    with sigint_deferred():
        from ..experiments.report import write_report
    paths = write_report(args.dir)
    if paths["incomplete"]:
        say(f"tensegrity: warning: {args.dir}: {paths['incomplete']}")
    print(f"report: {paths['markdown']} and {paths['html']} (figures in {paths['directory']})")
    return 0
