"""The run journal: a run directory with `run.json` and `trials.jsonl`, crash-safe and resumable.

`trials.jsonl` holds one JSON object per finished trial, appended, flushed and fsynced before the
optimiser is asked for the next gait: a run killed at any moment loses at most the trial that was
running. Reading keeps every complete, valid line (a last line that lost only its newline
included) and ignores blank lines; a half-written last line (the process died while writing it)
is set aside in `trials.jsonl.torn` with a warning. Anything else wrong is an error that names
the line and what is wrong with it; `check` lists every such problem and `repair` sets the bad
lines aside in `trials.rejected.jsonl` without dropping any valid trial.

One process at a time owns a run directory: `create` and `open` take an exclusive lock on
`DIR/.lock` (released when the journal is closed or the process dies, SIGKILL included).

    records.py   TrialRecord: one trial, checked field by field; the files' names and errors
    files.py     atomic writes, the directory lock and its holder, new directories
    reading.py   reading trials.jsonl and run.json, naming every problem; check
    store.py     Journal: create, open (resume), append
    repair.py    repair: every valid trial kept, the rest set aside
"""

from .files import DirectoryLock, new_directory
from .reading import check, read_info, read_records
from .records import (
    FORMAT,
    LOCK_FILE,
    REJECTED_FILE,
    RUN_FILE,
    STATUSES,
    TORN_FILE,
    TRIALS_FILE,
    JournalBusy,
    JournalError,
    TrialRecord,
    settings_digest,
)
from .repair import RepairReport, repair
from .store import Journal

__all__ = [
    "FORMAT",
    "LOCK_FILE",
    "REJECTED_FILE",
    "RUN_FILE",
    "STATUSES",
    "TORN_FILE",
    "TRIALS_FILE",
    "DirectoryLock",
    "Journal",
    "JournalBusy",
    "JournalError",
    "RepairReport",
    "TrialRecord",
    "check",
    "new_directory",
    "read_info",
    "read_records",
    "repair",
    "settings_digest",
]
