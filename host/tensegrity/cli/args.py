"""The command line's argument types: each says in one line what was wrong and what is
allowed, and argparse exits 2 with it."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import NoReturn

from ..robots import parse_robot_spec


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # one line that says what was wrong and what is allowed; exit code 2 like argparse
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        # argparse takes "-inf", "-nan" or "-1e3" for an option (it knows only -1 and -.5 as
        # numbers) and then says "V3 is required": a leading space makes them the values
        # they are, for the value checks to judge; no option of ours looks like a number
        args = sys.argv[1:] if args is None else list(args)
        return super().parse_args([_number_as_value(a) for a in args], namespace)


def _number_as_value(arg: str) -> str:
    if arg.startswith("-") and not arg.startswith("--"):
        try:
            float(arg)
        except ValueError:
            return arg
        return " " + arg
    return arg


def int_at_least(low: int, what: str, high: int | None = None):
    """An integer >= low (and <= high, if given), named `what` in the message."""

    def parse(text: str) -> int:
        text = text.strip()  # " -3": see _number_as_value
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be an integer, got {text!r}") from None
        if high is not None and not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{what} must be in {low}..{high}, got {value}")
        if value < low:
            raise argparse.ArgumentTypeError(f"{what} must be >= {low}, got {value}")
        return value

    return parse


#: seeds are 32-bit unsigned integers (what MuJoCo, numpy's legacy seeding and a campaign's
#: replicate seeds all take); a larger one would be taken here and refused, or folded, later
SEED_MAX = 2**32 - 1
seed_number = int_at_least(0, "--seed", SEED_MAX)


def path_arg(text: str) -> Path:
    """A path option; an empty one ('') is refused, not taken as the current directory."""
    if not text.strip():
        raise argparse.ArgumentTypeError("a path must not be empty")
    return Path(text)


def seconds_at_most(what: str, high: float):
    def parse(text: str) -> float:
        text = text.strip()
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not math.isfinite(value) or not 0 < value <= high:
            raise argparse.ArgumentTypeError(f"{what} must be in (0, {high:g}], got {text}")
        return value

    return parse


def unit_float(text: str) -> float:
    text = text.strip()
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a speed must be a number, got {text!r}") from None
    if not 0.0 <= value <= 1.0:  # NaN fails this too
        raise argparse.ArgumentTypeError(f"a speed must be in [0, 1], got {text}")
    return value


def robot_spec(text: str) -> str:
    try:
        parse_robot_spec(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def add_gait(parser: argparse.ArgumentParser) -> None:
    for i in (1, 2, 3):
        parser.add_argument(
            f"v{i}",
            type=unit_float,
            metavar=f"V{i}",
            help=f"motor {i} speed in [0, 1] (0 full backward, 0.5 stopped, 1 full forward)",
        )


def check_config(robot: str) -> None:
    """A robot file's every mistake, from the standard library alone (no numerics yet)."""
    if parse_robot_spec(robot)[0] == "toml":
        from ..config import load

        load(robot)
