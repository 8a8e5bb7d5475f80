"""tensegrity flash: the firmware and its signing key onto a strut board (mpremote)."""

from __future__ import annotations

import argparse

from .args import path_arg
from .output import say


def add_parser(sub) -> None:
    fl = sub.add_parser("flash", help="copy the firmware to a strut board and check it answers")
    fl.add_argument("--port", required=True, help="the board's serial port (mpremote's name)")
    fl.add_argument(
        "--board",
        default=None,
        help="board profile: tinypico, esp32s3, picow, virtual (default: the config's,"
        " else tinypico)",
    )
    fl.add_argument("--config", type=path_arg, default=None, help="board config JSON to write")
    fl.add_argument("--no-check", action="store_true", help="skip the info check after reset")
    fl.add_argument(
        "--mpy",
        action="store_true",
        help="precompile the firmware with mpy-cross for the board (saves RAM)",
    )
    fl.add_argument(
        "--key",
        choices=("auto", "new", "none"),
        default="auto",
        help="the board's signing key (protocol/SPEC.md 7): auto, this laptop's key for the"
        " board or else a new one; new, a new one (rotation); none, unsigned commands",
    )
    fl.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from ..flash import flash

    info = flash(
        args.port,
        args.board,
        args.config,
        check=not args.no_check,
        log=say,
        mpy=args.mpy,
        key=args.key,
    )
    if info:
        print(
            f"flashed: board {info['board']!r}, id {info['board_id']:#x}, protocol "
            f"{info['protocol']}, firmware {info['fw_major']}.{info['fw_minor']}."
            f"{info['fw_patch']}, signed commands {'on' if info['signing'] else 'off'}"
        )
    else:
        print("flashed")
    return 0
