"""The `tensegrity` command: one module per command group, this one dispatches.

Each command module adds its parser (`add_parser`) and names the function that runs it; the
errors a user can cause become one line and an exit code here, in one place: 1 for a
TensegrityError (or a ValueError a check raised) and for an OSError no check foresaw (the file
and why, never a traceback), 130 for Ctrl-C, 143 for SIGTERM, 2 for a bad option (argparse).
Only argparse and the standard library are imported at start (`--help` and `--version` answer
at once); each command imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from .. import TensegrityError, __version__
from ..robots import is_hardware
from . import (
    camera,
    drive,
    experiment,
    flash,
    journal,
    learn,
    monitor,
    protocol,
    qik,
    report,
    sim,
)
from .args import Parser, os_error_text
from .signals import Terminated, on_sigint, sigterm_interrupts

DESCRIPTION = """\
Learn gaits for a vibrating soft tensegrity robot by trial and error (Bayesian optimisation
after Rieffel & Mouret, Soft Robotics 2018), on the simulated robot or on a real one.

A gait is three motor speeds in [0, 1] (0 full backward, 0.5 stopped, 1 full forward); a trial
runs it for 3 s and scores the distance covered divided by 3 s, in cm/s.
"""

EPILOG = """\
examples:
  tensegrity learn --seed 1                 learn 30 trials on the simulated robot
  tensegrity learn --robot sim:damaged      the same, with one spring removed
  tensegrity learn --resume runs/DIR        continue an interrupted run
  tensegrity drive 0.05 1 0.05              one trial of one gait
  tensegrity learn --robot rig.toml         a real robot (see docs/hardware.md)
"""

#: the command groups, in the order --help lists them
COMMANDS = (learn, drive, monitor, flash, camera, sim, experiment, report, protocol, qik, journal)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tensegrity",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"tensegrity {__version__}")
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=Parser, metavar="COMMAND"
    )
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, on_sigint)
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:  # before any command ran: nothing to stop, nothing to resume
        print("tensegrity: interrupted", file=sys.stderr)
        return 130
    try:
        with sigterm_interrupts():  # SIGTERM (kill, a service manager) stops as Ctrl-C does
            return args.run(args, parser)
    except (TensegrityError, ValueError) as e:
        print(f"tensegrity: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        stopped = "; motors stopped" if _hardware_command(args) else ""
        how = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
        print(f"tensegrity: {how}{stopped}", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    except OSError as e:  # a file or device no check above foresaw: which, and why
        print(f"tensegrity: error: {os_error_text(e)}", file=sys.stderr)
        return 1
    except EOFError:
        print(
            "tensegrity: error: the operator's input closed; use --auto for unattended runs",
            file=sys.stderr,
        )
        return 1


def _hardware_command(args: argparse.Namespace) -> bool:
    if args.command in ("monitor", "flash", "qik", "protocol"):
        return True
    robot = getattr(args, "robot", None) or ""
    if args.command == "learn" and getattr(args, "resume", None) is not None:
        try:
            from ..journal import read_info

            robot = read_info(args.resume)["settings"]["robot"]
        except (TensegrityError, KeyError, TypeError):
            return False
    return is_hardware(robot)
