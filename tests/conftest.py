import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest


@pytest.fixture(autouse=True)
def _keys_of_this_test_only(tmp_path_factory, monkeypatch):
    """Signing keys (link/keys.py) go to a folder of each test's own, never the user's."""
    monkeypatch.setenv("TENSEGRITY_KEYS", str(tmp_path_factory.mktemp("keys")))


def pytest_xdist_auto_num_workers(config):
    """-n auto: one and a half workers a core. Many tests wait on a board, a subprocess or a
    real-time simulation rather than compute, and a third worker on two cores fills that idle
    time: 5.2 min against 6.5 with two workers, measured on a 2-core machine.

    On a machine that other work keeps busy, one more worker for every two processes that
    want a CPU besides (at most four workers a core): the scheduler shares the cores among
    the processes that are runnable, so three workers beside six busy processes get a third
    of the machine, six get half."""
    cpus = os.cpu_count() or 1
    workers = max(2, (3 * cpus) // 2)
    return min(4 * cpus, workers + round(_other_work() / 2))


def _other_work() -> float:
    """Processes that want a CPU besides this one, now: the median of five looks at the tasks
    runnable (/proc/loadavg's fourth field) over a fifth of a second, less this one; 0 where
    Linux does not say. Not the load average, which still counts a minute ago's work."""
    import statistics
    import time

    seen = []
    for _ in range(5):
        try:
            with open("/proc/loadavg") as f:
                seen.append(float(f.read().split()[3].split("/")[0]) - 1)
        except (OSError, IndexError, ValueError):
            return 0.0
        time.sleep(0.05)
    return max(0.0, statistics.median(seen))
