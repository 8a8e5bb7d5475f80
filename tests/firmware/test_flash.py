"""`tensegrity flash` end to end, against the unix port behind a pseudo-terminal."""

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from tensegrity.flash import FlashError, board_config, firmware_files

HERE = Path(__file__).resolve().parent


@pytest.fixture
def pty_board(tmp_path):
    root = tmp_path / "board"
    root.mkdir()
    # a session of its own, so that the interpreters the bridge starts go down with it
    proc = subprocess.Popen(
        [sys.executable, str(HERE / "pty_board.py"), str(root)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    device = proc.stdout.readline().strip()
    yield device, root
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "tensegrity", *args], capture_output=True, text=True, timeout=180
    )


def test_flash_copies_verifies_resets_and_checks_info(pty_board, tmp_path):
    device, root = pty_board
    config = tmp_path / "cfg.json"
    config.write_text(json.dumps({"name": "bench-3", "telemetry_hz": 0}))
    p = cli("flash", "--port", device, "--board", "virtual", "--config", str(config))
    assert p.returncode == 0, p.stderr
    assert "flashed: board 'bench-3'" in p.stdout and "firmware 0.1.0" in p.stdout
    for local, remote in firmware_files():
        assert (
            hashlib.sha256((root / remote).read_bytes()).digest()
            == hashlib.sha256(local.read_bytes()).digest()
        )
    written = json.loads((root / "config.json").read_text())
    assert written["board"] == "virtual" and written["name"] == "bench-3"
    # flashing again reaches the REPL past the running (idle) firmware
    p = cli("flash", "--port", device, "--board", "virtual", "--config", str(config))
    assert p.returncode == 0, p.stderr


def test_bad_board_config_is_refused_before_anything_is_copied(tmp_path):
    with pytest.raises(FlashError, match="board must be one of"):
        board_config("arduino", None)
    bad = tmp_path / "cfg.json"
    bad.write_text(json.dumps({"telemetry_hz": 2000}))
    with pytest.raises(FlashError, match="telemetry_hz must be an integer in 0..500"):
        board_config("tinypico", bad)
    p = cli("flash", "--port", "/dev/nonexistent", "--board", "virtual", "--config", str(bad))
    assert p.returncode == 1 and "telemetry_hz" in p.stderr


def test_firmware_ships_in_the_package():
    files = dict((remote, local) for local, remote in firmware_files())
    assert {"main.py", "boot.py", "strut/app.py", "strut/codec.py", "strut/schema.py"} <= set(files)
    assert "strut/__init__.py" not in files


def test_flash_precompiled_with_mpy_cross(pty_board, tmp_path):
    device, root = pty_board
    config = tmp_path / "cfg.json"
    config.write_text(json.dumps({"telemetry_hz": 0}))
    # first as source, then precompiled: the .py files must go, the .mpy ones run
    assert (
        cli("flash", "--port", device, "--board", "virtual", "--config", str(config)).returncode
        == 0
    )
    p = cli("flash", "--port", device, "--board", "virtual", "--config", str(config), "--mpy")
    assert p.returncode == 0, p.stderr
    assert "firmware 0.1.0" in p.stdout
    strut = sorted(f.name for f in (root / "strut").iterdir())
    assert "app.mpy" in strut and "codec.mpy" in strut and "schema.mpy" in strut
    assert not [f for f in strut if f.endswith(".py")]
    assert (root / "main.py").exists()
