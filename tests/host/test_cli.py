"""The `tensegrity learn` command, run as a real process: outputs, errors, kill and resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tensegrity.cli import main

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def cli(*args, check=True):
    p = subprocess.run(
        [sys.executable, "-m", "tensegrity", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    if check and p.returncode != 0:
        raise AssertionError(f"exit {p.returncode}: {p.stderr}")
    return p


def trials(path):
    out = []
    for line in (Path(path) / "trials.jsonl").read_text().splitlines():
        d = json.loads(line)
        d.pop("wall_time")
        out.append(d)
    return out


def test_learn_writes_run_json_trials_and_curve(tmp_path):
    p = cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "8",
        "--seed",
        "2",
        "--out",
        str(tmp_path / "r"),
    )
    run = json.loads((tmp_path / "r" / "run.json").read_text())
    assert run["settings"] == {
        "robot": "function:corners",
        "algorithm": "bo-prior",
        "profile": "paper",
        "maximiser": None,
        "trials": 8,
        "seed": 2,
    }
    assert run["profile"]["kappa"] == 0.2 and "numpy" in run["versions"]
    t = trials(tmp_path / "r")
    assert len(t) == 8 and all(r["status"] == "kept" for r in t)
    assert set(t[0]) >= {
        "index",
        "x",
        "speed_cm_s",
        "distance_cm",
        "duration_s",
        "stopped_on_yaw",
        "status",
    }
    assert (tmp_path / "r" / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert "best speed:" in p.stdout and "best gait:" in p.stdout
    assert "trial   8/8" in p.stderr


@pytest.mark.parametrize(
    "args,message",
    [
        (["--trials", "0"], "--trials must be >= 1"),
        (["--trials", "x"], "--trials must be an integer"),
        (["--seed", "-3"], "--seed must be >= 0"),
        (["--algorithm", "sgd"], "choose from 'bo-prior', 'bo', 'random'"),
        (["--profile", "new"], "choose from 'paper', 'authors-2018', 'modern'"),
        (["--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_bad_options_exit_2_with_one_line(args, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(["learn", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_resume_refuses_other_settings(tmp_path, capsys):
    cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "2",
        "--seed",
        "1",
        "--out",
        str(tmp_path / "r"),
        "--no-plot",
    )
    with pytest.raises(SystemExit) as e:
        main(["learn", "--resume", str(tmp_path / "r"), "--algorithm", "random"])
    assert e.value.code == 2 and "--algorithm cannot be given" in capsys.readouterr().err


def test_bad_robot_and_missing_run_are_errors_not_tracebacks(tmp_path):
    p = cli("learn", "--robot", "warp:drive", "--out", str(tmp_path / "r"), check=False)
    assert p.returncode == 1 and "unknown robot 'warp:drive'" in p.stderr
    assert "Traceback" not in p.stderr
    p = cli("learn", "--resume", str(tmp_path / "none"), check=False)
    assert p.returncode == 1 and "run.json is missing" in p.stderr


def _kill_after(args, out, n_lines):
    proc = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", *args, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=ENV,
    )
    path = Path(out) / "trials.jsonl"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists() and path.read_bytes().count(b"\n") >= n_lines:
                break
            time.sleep(0.005)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    return path.read_bytes().count(b"\n")


@pytest.mark.parametrize("algorithm", ["bo-prior", "bo"])
def test_resume_after_sigkill_gives_the_uninterrupted_trials(tmp_path, algorithm):
    # the CMA-ES maximiser takes ~0.1 s a suggestion: slow enough to kill between trials
    args = [
        "learn",
        "--algorithm",
        algorithm,
        "--maximiser",
        "cmaes",
        "--trials",
        "14",
        "--seed",
        "11",
        "--no-plot",
        "--quiet",
    ]
    cli(*args, "--out", str(tmp_path / "whole"))
    whole = trials(tmp_path / "whole")
    assert len(whole) == 14
    out = tmp_path / "killed"
    killed_at = [_kill_after(args, out, 3)]
    for n in (7, 12):
        killed_at.append(
            _kill_after(["learn", "--resume", str(out), "--quiet", "--no-plot"], out, n)
        )
    cli("learn", "--resume", str(out), "--quiet", "--no-plot")
    assert trials(out) == whole
    assert killed_at[0] < 14  # it really was killed before the end


def test_resume_after_a_torn_last_line(tmp_path):
    out = tmp_path / "r"
    cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "6",
        "--seed",
        "4",
        "--out",
        str(out),
        "--no-plot",
    )
    whole = trials(out)
    path = out / "trials.jsonl"
    lines = path.read_bytes().split(b"\n")
    path.write_bytes(b"\n".join(lines[:4]) + b"\n" + lines[4][:17])
    p = cli("learn", "--resume", str(out), "--no-plot")
    assert "line 5 is incomplete" in p.stderr
    assert trials(out) == whole


def test_resume_can_extend_a_finished_run(tmp_path):
    out = tmp_path / "r"
    cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "4",
        "--seed",
        "4",
        "--out",
        str(out),
        "--no-plot",
    )
    cli("learn", "--resume", str(out), "--trials", "6", "--no-plot")
    longer = tmp_path / "long"
    cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "6",
        "--seed",
        "4",
        "--out",
        str(longer),
        "--no-plot",
    )
    assert trials(out) == trials(longer)


def test_default_robot_is_the_simulated_intact_robot(tmp_path):
    p = cli(
        "learn",
        "--trials",
        "2",
        "--seed",
        "1",
        "--out",
        str(tmp_path / "r"),
        "--no-plot",
        "--render-best",
    )
    run = json.loads((tmp_path / "r" / "run.json").read_text())
    assert run["settings"]["robot"] == "sim:intact"
    assert len(trials(tmp_path / "r")) == 2
    assert (tmp_path / "r" / "best_gait.gif").read_bytes()[:6] == b"GIF89a"
    assert "best gait, rendered" in p.stdout


def test_sim_render_writes_a_gif_and_refuses_bad_gaits(tmp_path, capsys):
    cli(
        "sim",
        "render",
        "--gait",
        "0.05",
        "1",
        "0.05",
        "--seconds",
        "0.3",
        "--out",
        str(tmp_path / "g.gif"),
    )
    assert (tmp_path / "g.gif").read_bytes()[:6] == b"GIF89a"
    with pytest.raises(SystemExit) as e:
        main(["sim", "render", "--gait", "0.5", "1.2", "0", "--out", str(tmp_path / "x.gif")])
    assert e.value.code == 2 and "a speed must be in [0, 1], got 1.2" in capsys.readouterr().err
