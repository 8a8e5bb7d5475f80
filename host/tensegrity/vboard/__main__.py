"""python -m tensegrity.vboard ROOT [--board NAME] [--listen tcp://HOST:PORT] [--battery V]:
prints the serial device, then serves until killed; SIGHUP power-cycles the board."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from .. import TensegrityError
from .board import VirtualBoard
from .files import prepare_root


def _package_doc() -> str:
    from . import __doc__ as doc

    return doc or ""


def main(
    argv: list[str] | None = None,
) -> None:  # pragma: no cover - exercised by tests
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m tensegrity.vboard",
        description=_package_doc(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "root",
        type=Path,
        nargs="?",
        default=None,
        help="the board's filesystem (default: a new one with this firmware)",
    )
    ap.add_argument("--board", default=None, help="board profile (default: the config's)")
    ap.add_argument(
        "--listen",
        default=None,
        metavar="tcp://HOST:PORT",
        help="the firmware's link is TCP on this address (default: USB, a pty)",
    )
    ap.add_argument("--battery", type=float, default=3.9, help="battery voltage (V)")
    args = ap.parse_args(argv)
    try:
        if args.root is None or args.listen is not None:
            args.root = prepare_root(args.root, args.board or "virtual", args.listen)
        board = VirtualBoard(args.root, args.board, battery_v=args.battery)
    except TensegrityError as e:
        sys.exit(f"vboard: error: {e}")
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
    # SIGHUP: unplugged and plugged in again (a reboot for `protocol check --reboot`)
    signal.signal(signal.SIGHUP, lambda *a: board.power_cycle())
    print(board.device, flush=True)  # after the handlers: a caller may signal at once
    try:
        board.serve()
    finally:
        board.close()


if __name__ == "__main__":  # pragma: no cover
    main()
