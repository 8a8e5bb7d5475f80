"""Deadlines for tests that wait on a board, a socket or a subprocess, scaled for a loaded
machine: a deadline is the longest a healthy wait may take, not how long it should take.

The factor is TENSEGRITY_TEST_SLOWDOWN if set, else 1 + the 1-minute load average per core
(a 2-core machine running the suite on 2 workers beside two busy processes has a load of about
4: factor 3), between 1 and 10. A wait that ends early costs nothing more; only a hang is
slower to report.
"""

from __future__ import annotations

import os


def slowdown() -> float:
    given = os.environ.get("TENSEGRITY_TEST_SLOWDOWN")
    if given:
        return max(1.0, float(given))
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:  # pragma: no cover - no load average on this system
        load = 1.0
    return min(10.0, max(1.0, 1.0 + load))


def scaled(seconds: float) -> float:
    """`seconds` as a deadline on this machine now."""
    return seconds * slowdown()
