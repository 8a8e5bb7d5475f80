"""The command line's argument types: each says in one line what was wrong and what is
allowed, and argparse exits 2 with it."""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import sys
from pathlib import Path
from typing import NoReturn

from .. import TensegrityError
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


def os_error_text(e: OSError) -> str:
    """An OSError as one line: the file it was about and why ("nodir/x.json: No such file or
    directory"), where Python's own text would quote errno and a tuple."""
    why = e.strerror or str(e) or type(e).__name__
    if e.filename is None:
        return why
    if getattr(e, "filename2", None) is not None:
        return f"{e.filename} -> {e.filename2}: {why}"
    return f"{e.filename}: {why}"


def writable_file(path: Path, what: str) -> Path:
    """`path` as a file this command can write, checked before any work is done: its folder
    exists and can be written, and no folder stands at its name. A TensegrityError says which
    of these fails (the write itself may still fail later, on a full disk say: the caller says
    so too)."""
    path = Path(path)
    try:
        if path.is_dir():
            raise TensegrityError(f"{what} {path}: is a folder; give a file's name")
        parent = path.parent
        if not parent.is_dir():
            raise TensegrityError(f"{what} {path}: the folder {parent} does not exist")
        exists = path.exists()
    except OSError as e:  # a folder above it that cannot be looked into
        raise TensegrityError(f"{what} {path}: {os_error_text(e)}") from None
    if exists and not os.access(path, os.W_OK):
        raise TensegrityError(f"{what} {path}: it cannot be written (permission denied)")
    # what the modes allow, the file system may still refuse (/proc, a read-only mount): a
    # file made and removed there says for sure
    probe = parent / f".{path.name}.{os.getpid()}.probe"
    try:
        probe.open("x").close()
        probe.unlink()
    except OSError as e:
        why = "permission denied" if e.errno in (errno.EACCES, errno.EPERM) else e.strerror
        raise TensegrityError(
            f"{what} {path}: the folder {parent} cannot be written ({why})"
        ) from None
    return path


@contextlib.contextmanager
def writing(what: str, path: Path):
    """A block in which an OSError is one TensegrityError: what could not be written, and why."""
    try:
        yield
    except OSError as e:
        why = "permission denied" if e.errno in (errno.EACCES, errno.EPERM) else e.strerror
        raise TensegrityError(f"cannot write {what} {path}: {why or e}") from None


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


def port_url(text: str) -> str:
    """--port: a serial port or pyserial URL; a socket:// one with a host and a valid port."""
    from ..config import url_problem

    if not text.strip():
        raise argparse.ArgumentTypeError("a port must not be empty")
    problem = url_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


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
