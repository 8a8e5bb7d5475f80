"""firmware/main.py itself, with board "virtual", on the MicroPython unix port over stdio."""

import json
import os
import select
import shutil
import subprocess
from pathlib import Path

from tensegrity.link.codec import StreamDecoder, encode

from tests.protocol.conftest import micropython_command

ROOT = Path(__file__).resolve().parents[2]


def install(root: Path, config: dict) -> None:
    (root / "strut").mkdir()
    for name in ("main.py", "boot.py"):
        shutil.copy(ROOT / "firmware" / name, root / name)
    for f in (ROOT / "firmware" / "strut").glob("*.py"):
        shutil.copy(f, root / "strut" / f.name)
    shutil.copy(ROOT / "protocol" / "schema.py", root / "strut" / "schema.py")
    (root / "config.json").write_text(json.dumps(config))


def test_main_answers_over_stdio(tmp_path):
    install(tmp_path, {"board": "virtual", "telemetry_hz": 0, "name": "bench"})
    commands = (
        b"\x00"
        + encode("get_info", 0)
        + encode("set_speeds", 1, m1=0.5, m2=0.0, m3=0.0, ttl_ms=0)
        + encode("stop", 2)
    )
    proc = subprocess.Popen(
        [micropython_command(), "main.py"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        env={**os.environ, "MICROPYPATH": ".frozen"},
    )
    try:
        proc.stdin.write(commands)
        proc.stdin.flush()
        dec, msgs = StreamDecoder(), []
        while len(msgs) < 4:
            ready, _, _ = select.select([proc.stdout], [], [], 5.0)
            assert ready, f"no answer within 5 s; got {[m.name for m in msgs]}"
            data = os.read(proc.stdout.fileno(), 4096)
            assert data, proc.stderr.read()
            msgs += dec.feed(data)
    finally:
        proc.kill()
        proc.wait()
    names = [m.name for m in msgs]
    assert names[:4] == ["info", "ack", "ack", "ack"], names
    assert msgs[0].fields()["board"] == "bench"
    assert [m.fields()["acked_seq"] for m in msgs[1:4]] == [0, 1, 2]


def test_bad_config_is_refused_with_the_key_named(tmp_path):
    install(tmp_path, {"board": "virtual", "telemetry_hz": 900})
    p = subprocess.run(
        [micropython_command(), "main.py"],
        input=b"",
        capture_output=True,
        cwd=tmp_path,
        env={**os.environ, "MICROPYPATH": ".frozen"},
        timeout=5,
    )
    assert p.returncode != 0
    assert b"telemetry_hz must be an integer in 0..500, got 900" in p.stdout + p.stderr
