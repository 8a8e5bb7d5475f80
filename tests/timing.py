"""Deadlines for tests that wait on a board, a socket or a subprocess, scaled for a loaded
machine: a deadline is the longest a healthy wait may take, not how long it should take.

The factor is TENSEGRITY_TEST_SLOWDOWN if set, else 1 + the load per core (a 2-core machine
running the suite on 2 workers beside two busy processes has a load of about 4: factor 3),
between 1 and 10. The load is the larger of the 1-minute average and the tasks runnable right
now: the average lags a burst by a minute (six busy processes started with the suite read as
no load at first). A wait that ends early costs nothing more; only a hang is slower to report.

A deadline that the machine's busyness can break (a board's stop measured from outside it)
allows, besides, for the time the processes concerned waited for a CPU while it ran:
`cpu_wait_s(pid)`, from Linux's scheduler statistics, says how long that was.
"""

from __future__ import annotations

import os


def slowdown() -> float:
    given = os.environ.get("TENSEGRITY_TEST_SLOWDOWN")
    if given:
        return max(1.0, float(given))
    try:
        load = max(os.getloadavg()[0], _runnable_now()) / (os.cpu_count() or 1)
    except OSError:  # pragma: no cover - no load average on this system
        load = 1.0
    return min(10.0, max(1.0, 1.0 + load))


def _runnable_now() -> float:
    """The tasks runnable now, less this one (/proc/loadavg's fourth field), or 0."""
    try:
        with open("/proc/loadavg") as f:
            running = f.read().split()[3].split("/")[0]
        return max(0.0, float(running) - 1)
    except (OSError, IndexError, ValueError):  # not Linux
        return 0.0


def cpu_wait_s(*pids: int) -> float:
    """Seconds the threads of these processes (0: this one) have spent runnable but waiting
    for a CPU, since they started: the second field of /proc/PID/task/TID/schedstat (run
    queue time, ns). Two readings bracket a block; their difference is the part of the
    block's duration that the machine, not the code, took. 0 where Linux does not say."""
    total = 0
    for pid in pids or (0,):
        base = f"/proc/{pid or os.getpid()}/task"
        try:
            tids = os.listdir(base)
        except OSError:
            continue
        for tid in tids:
            try:
                with open(f"{base}/{tid}/schedstat") as f:
                    total += int(f.read().split()[1])
            except (OSError, IndexError, ValueError):  # a thread that ended meanwhile
                continue
    return total / 1e9


def scaled(seconds: float) -> float:
    """`seconds` as a deadline on this machine now."""
    return seconds * slowdown()
