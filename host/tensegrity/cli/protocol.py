"""tensegrity protocol check: a live board's protocol against protocol/SPEC.md."""

from __future__ import annotations

import argparse
import sys

from .. import TensegrityError
from .args import Parser, int_at_least, path_arg, port_url, seed_number


def add_parser(sub) -> None:
    proto = sub.add_parser(
        "protocol",
        help="test a board's protocol against protocol/SPEC.md",
        description="Property tests (hypothesis) of a live board, any implementation, at a "
        "pyserial URL: one line per rule, the smallest failing frame for a rule that fails. "
        "Motors run at most at 0.2 of full speed and are stopped at the end.",
    )
    psub = proto.add_subparsers(
        dest="protocol_command", required=True, parser_class=Parser, metavar="PROTOCOLCOMMAND"
    )
    pcheck = psub.add_parser("check", help="check a board at a URL against SPEC.md")
    pcheck.add_argument(
        "--port",
        required=True,
        type=port_url,
        help="the board's pyserial URL (/dev/ttyUSB0, socket://...)",
    )
    pcheck.add_argument(
        "--key",
        type=path_arg,
        default=None,
        help="the board's key file (default: the one this laptop holds for the board's id, if "
        "it signs)",
    )
    pcheck.add_argument(
        "--examples",
        type=int_at_least(1, "--examples"),
        default=25,
        help="generated cases per property rule (default 25)",
    )
    pcheck.add_argument(
        "--seed",
        type=seed_number,
        default=None,
        help="vary the generated cases with this seed (default: the same cases every run)",
    )
    pcheck.add_argument(
        "--reboot",
        metavar="COMMAND",
        default=None,
        help="a shell command that reboots the board (a relay on its power, `mpremote reset`): "
        "the rules that need a reboot run only with it",
    )
    pcheck.add_argument(
        "--reboot-kind",
        choices=("power", "reset"),
        default=None,
        help="what --reboot does: power (cuts the power: the next session is told nothing) or "
        "reset (machine.reset(), as mpremote reset: it is told fault 9, or 2 on an RP2040); "
        "unsaid, only what no reboot may be told is checked",
    )
    pcheck.add_argument("--baud", type=int_at_least(1200, "--baud"), default=115200)
    proto.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    try:
        import hypothesis  # noqa: F401
    except ImportError:
        print(
            "tensegrity: error: protocol check needs hypothesis: pip install hypothesis",
            file=sys.stderr,
        )
        return 1
    import serial

    from ..link import keys
    from ..link.conformance import check

    key = None if args.key is None else keys.read_key(args.key)
    reboot = None if args.reboot is None else _shell_reboot(args.reboot)
    failed = not_run = 0
    try:
        results = check(
            args.port,
            key,
            args.examples,
            args.baud,
            reboot,
            args.seed,
            reboot_kind=args.reboot_kind,
        )
        for result in results:
            print(result.line(), flush=True)
            failed += not result.passed
            not_run += result.not_run
    except serial.SerialException as e:
        raise TensegrityError(f"cannot talk to {args.port}: {e}") from e
    summary = "all rules run passed" if not failed else f"{failed} rule(s) failed"
    if not_run:
        summary += f", {not_run} not run"
    print(f"{summary}; motors stopped")
    return 1 if failed else 0


def _shell_reboot(command: str):
    import subprocess

    def reboot() -> None:
        p = subprocess.run(command, shell=True, capture_output=True, text=True, timeout=60)
        if p.returncode != 0:
            raise TensegrityError(
                f"the reboot command {command!r} failed ({p.returncode}): {p.stderr.strip()}"
            )

    return reboot
