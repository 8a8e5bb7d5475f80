"""Repair: keep every valid trial (a line written twice is one), set every other line aside."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .files import DirectoryLock, fsync_dir
from .reading import parse_line, read_info, read_lines
from .records import REJECTED_FILE, TRIALS_FILE, JournalError, TrialRecord


@dataclass(frozen=True)
class RepairReport:
    kept: int
    rejected: int
    renumbered: int
    backup: Path | None


def repair(path: str | os.PathLike[str]) -> RepairReport:
    """Keep every valid trial, renumbered in file order; set every other line aside.

    The original file is kept as trials.jsonl.bak; rejected lines go to trials.rejected.jsonl
    with their line number and the reason. Never drops a valid trial.
    """
    p = Path(path)
    read_info(p)
    lock = DirectoryLock(p)
    lock.acquire()
    try:
        trials = p / TRIALS_FILE
        if trials.is_dir():
            raise JournalError(f"{trials} is a directory: move it away, then run repair again")
        if not trials.exists():
            trials.touch()
        lines, _ = read_lines(trials)
        kept: list[TrialRecord] = []
        rejected: list[dict[str, Any]] = []
        renumbered = 0
        n_data = 0
        originals: dict[TrialRecord, int] = {}  # each line's record as written: its line
        for number, raw in lines:
            if not raw.strip():
                continue
            try:
                r = parse_line(raw)
            except ValueError as e:
                rejected.append(
                    {
                        "line": number,
                        "reason": str(e),
                        "text": raw.decode("utf-8", "replace"),
                    }
                )
                continue
            if r in originals:
                # the same record again, to the time stamp: one measurement written twice (a
                # copied line, a replayed write), not a second trial
                rejected.append(
                    {
                        "line": number,
                        "reason": f"a copy of line {originals[r]} (the same trial twice)",
                        "text": raw.decode("utf-8", "replace"),
                    }
                )
                continue
            originals[r] = number
            fixed = TrialRecord(**{**asdict(r), "index": len(kept), "trial": n_data})
            renumbered += fixed != r
            kept.append(fixed)
            if fixed.value is not None:
                n_data += 1
        if (
            not rejected
            and not renumbered
            and trials.read_bytes() == b"".join((r.to_json() + "\n").encode() for r in kept)
        ):
            return RepairReport(len(kept), 0, 0, None)
        backup = p / (TRIALS_FILE + ".bak")
        os.replace(trials, backup)
        tmp = p / (TRIALS_FILE + ".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            for r in kept:
                f.write(r.to_json() + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, trials)
        if rejected:
            with open(p / REJECTED_FILE, "a", encoding="utf-8") as f:
                for r in rejected:
                    f.write(json.dumps(r) + "\n")
                f.flush()
                os.fsync(f.fileno())
        fsync_dir(p)
        return RepairReport(len(kept), len(rejected), renumbered, backup)
    finally:
        lock.release()
