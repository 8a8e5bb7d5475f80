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
    time: 5.2 min against 6.5 with two workers, measured on a 2-core machine."""
    return max(2, (3 * (os.cpu_count() or 1)) // 2)
