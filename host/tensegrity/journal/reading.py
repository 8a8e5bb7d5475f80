"""Reading trials.jsonl: every complete, valid line kept, each problem named with its line
number; run.json read without taking the run; check."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .records import (
    FORMAT,
    REJECTED_FILE,
    RUN_FILE,
    START_FILES,
    TORN_FILE,
    TRIALS_FILE,
    JournalError,
    TrialRecord,
    settings_digest,
)


@dataclass(frozen=True)
class Problem:
    """One thing wrong in trials.jsonl: the line (1-based), what is wrong, and its fix."""

    line: int
    text: str
    fatal: bool

    def __str__(self) -> str:
        return f"line {self.line}: {self.text}"


@dataclass
class Reading:
    records: list[TrialRecord]
    problems: list[Problem]
    #: byte length of the part of the file to keep (the torn tail, if any, is after it)
    keep_bytes: int
    #: the last line is valid but lost its newline
    needs_newline: bool
    torn: bytes


def read_lines(path: Path) -> tuple[list[tuple[int, bytes]], bool]:
    """(line number, bytes) for every line, and whether the file ends in a newline."""
    data = path.read_bytes()
    if not data:
        return [], True
    lines = data.split(b"\n")
    ends_with_newline = lines[-1] == b""
    if ends_with_newline:
        lines.pop()
    return list(enumerate(lines, start=1)), ends_with_newline


def parse_line(raw: bytes) -> TrialRecord:
    try:
        d = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError("not UTF-8 text") from None
    except ValueError as e:
        raise ValueError(f"not valid JSON ({e})") from None
    return TrialRecord.from_dict(d)


def read_trials(path: Path) -> Reading:
    if path.is_dir():
        raise JournalError(
            f"{path} is a directory, not the journal file; move it away (a run's trials.jsonl "
            "is a file)"
        )
    if not path.exists():
        return Reading([], [], 0, False, b"")
    try:
        lines, ends_with_newline = read_lines(path)
    except OSError as e:
        raise JournalError(f"{path} cannot be read: {e.strerror or e}") from e
    records: list[TrialRecord] = []
    problems: list[Problem] = []
    keep = 0
    torn = b""
    needs_newline = False
    n_data = 0
    for number, raw in lines:
        is_last = number == len(lines)
        length = len(raw) + (0 if is_last and not ends_with_newline else 1)
        if not raw.strip():
            keep += length
            continue
        try:
            record = parse_line(raw)
        except ValueError as e:
            if is_last and not ends_with_newline:
                torn = raw
                problems.append(
                    Problem(
                        number,
                        f"incomplete ({e}): the run was interrupted while writing it; it is "
                        f"set aside in {TORN_FILE} and that trial will be run again",
                        False,
                    )
                )
                break
            problems.append(Problem(number, f"{e}: {_excerpt(raw)}", True))
            keep += length
            continue
        expected = len(records)
        copy_of = next((i for i, r in enumerate(records) if r == record), None)
        if copy_of is not None:
            problems.append(
                Problem(
                    number,
                    f"a copy of the trial of index {copy_of} (the same line twice); repair "
                    "keeps one",
                    True,
                )
            )
            keep += length
            continue
        if record.index != expected:
            again = record.index < expected
            why = (
                f"index {record.index} again (two processes wrote to this run?)"
                if again
                else f"index {record.index}, expected {expected} (a line is missing?)"
            )
            problems.append(Problem(number, why, True))
        elif record.trial != n_data:
            problems.append(
                Problem(
                    number,
                    f"trial {record.trial}, expected {n_data} from the lines before",
                    True,
                )
            )
        records.append(record)
        if record.value is not None:
            n_data += 1
        keep += length
        if is_last and not ends_with_newline:
            needs_newline = True
    return Reading(records, problems, keep, needs_newline, torn)


def _excerpt(raw: bytes, n: int = 60) -> str:
    text = raw.decode("utf-8", "replace")
    return repr(text if len(text) <= n else text[:n] + "...")


def repair_hint(p: Path) -> str:
    return (
        f"`tensegrity journal check {p}` lists every problem; `tensegrity journal repair {p}` "
        f"sets the bad lines aside in {REJECTED_FILE} (no valid trial is dropped)"
    )


def read_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """run.json of a run directory, checked; JournalError saying what is wrong otherwise."""
    p = Path(path)
    run_file = p / RUN_FILE
    if not p.exists():
        raise JournalError(f"{p} is not a run directory: it does not exist ({RUN_FILE} is missing)")
    if not p.is_dir():
        raise JournalError(f"{p} is not a run directory: it is a file")
    if not run_file.is_file():
        if {e.name for e in p.iterdir()} <= START_FILES:
            raise JournalError(
                f"{p} has no {RUN_FILE}: the run was stopped before it started, and no trial "
                f"was run; start it afresh with the command that created it (its --out {p})"
            )
        raise JournalError(f"{p} is not a run directory: {RUN_FILE} is missing")
    try:
        info = json.loads(run_file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise JournalError(f"{run_file} cannot be read: {e}") from e
    if not isinstance(info, dict):
        raise JournalError(
            f"{run_file} must hold a JSON object (a run's settings), got {type(info).__name__}"
        )
    if info.get("format") != FORMAT:
        raise JournalError(f"{run_file}: format {info.get('format')!r}, expected {FORMAT!r}")
    digest = info.get("digest")
    if digest is not None and digest != settings_digest(info):
        raise JournalError(
            f"{run_file} was edited after the run started: its settings no longer match the "
            "digest recorded with them, so resuming would not continue the same run; restore "
            "the file, or start a new run with the settings you want"
        )
    return info


# check and repair, for `tensegrity journal`
def read_records(path: str | os.PathLike[str]) -> list[TrialRecord]:
    """A run's trials, read without taking the run (another program may be running it): the
    valid lines; a torn last line is left out."""
    p = Path(path)
    read_info(p)  # a clear error if this is not a run directory
    reading = read_trials(p / TRIALS_FILE)
    bad = [q for q in reading.problems if not reading.torn or q is not reading.problems[-1]]
    if bad:
        raise JournalError(f"{p / TRIALS_FILE}: {bad[0]}; {repair_hint(p)}")
    return reading.records


def check(path: str | os.PathLike[str]) -> list[str]:
    """Every problem of a run directory, one line each; empty when it can be resumed as is."""
    p = Path(path)
    try:
        read_info(p)
    except JournalError as e:
        return [str(e)]
    reading = read_trials(p / TRIALS_FILE)
    out = [str(q) for q in reading.problems]
    if reading.needs_newline:
        out.append(f"line {len(reading.records)}: valid, but the file lacks its final newline")
    return out
