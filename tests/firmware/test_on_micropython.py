"""The firmware's tests, run under the real MicroPython unix port with fake hardware."""

import os
import subprocess
from pathlib import Path

import pytest

from tests.protocol.conftest import micropython_command

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
MODULES = sorted(p.stem for p in HERE.glob("fw_test_*.py"))
#: a small heap for the firmware's modules compiled from source with one test module beside
#: them: a canary for the firmware's growth (benchmarks/firmware_heap.py measures the boot).
#: 104k until the allocation-free HMAC (hmac256.py: viper code to compile) took 2 KB more;
#: 106k until the TCP link kept a newcomer apart from the host that holds the link and answers
#: went back where their command came from (SPEC.md 4: 0.8 KB more of links.py, more of app.py,
#: and their compile's peak: fw_test_alloc, the most fragmented, passes from 112k); 116k since
#: protocol 1.4 gave each TCP connection its own decoder state and numbering, kept the floor
#: in two files and taught the board to say why it cannot start (fw_test_auth passes from 115k)
SMALL_HEAP = "116k"


def run(module: str, heap: str | None = None) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "MICROPYPATH": f".frozen:{HERE}:{ROOT / 'firmware' / 'strut'}:{ROOT / 'protocol'}",
    }
    cmd = [micropython_command()] + (["-X", f"heapsize={heap}"] if heap else [])
    return subprocess.run(
        [*cmd, str(HERE / "mp_runner.py"), module],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


@pytest.mark.parametrize("module", MODULES)
def test_firmware_module(module):
    p = run(module, SMALL_HEAP)
    lines = p.stdout.splitlines()
    failures = [line for line in lines if line.startswith("FAIL")]
    assert p.returncode == 0 and not failures, p.stdout + p.stderr
    assert sum(line.startswith("PASS") for line in lines) >= 3, p.stdout + p.stderr
