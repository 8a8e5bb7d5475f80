"""The `tensegrity learn` command, run as a real process: outputs, errors, kill and resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tensegrity.cli.main import main

from tests.timing import scaled

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def cli(*args, check=True):
    p = subprocess.run(
        [sys.executable, "-m", "tensegrity", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=scaled(300),
    )
    if check and p.returncode != 0:
        raise AssertionError(f"exit {p.returncode}: {p.stderr}")
    return p


def trials(path):
    out = []
    for line in (Path(path) / "trials.jsonl").read_text().splitlines():
        if not line.strip():
            continue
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
        "prior": None,
        "prior_from": None,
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
    assert "best trial:" in p.stdout and "recommended gait:" in p.stdout
    assert "model estimate" in p.stdout and "elapsed" in p.stderr and "left" in p.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["trials"] == 8 and len(summary["recommended"]["x"]) == 3
    assert "trial   8/8" in p.stderr


@pytest.mark.parametrize(
    "args,message",
    [
        (["--trials", "0"], "--trials must be >= 1"),
        (["--trials", "x"], "--trials must be an integer"),
        (["--seed", "-3"], "--seed must be in 0..4294967295, got -3"),
        (["--seed", str(2**70)], f"--seed must be in 0..4294967295, got {2**70}"),
        (["--out", ""], "argument --out: a path must not be empty"),
        (["--resume", " "], "argument --resume: a path must not be empty"),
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
    assert p.returncode == 2 and "unknown robot 'warp:drive'" in p.stderr
    assert "Traceback" not in p.stderr
    p = cli("learn", "--resume", str(tmp_path / "none"), check=False)
    assert p.returncode == 1 and "run.json is missing" in p.stderr


def _kill_after(args, out, n_lines):
    where = [] if "--resume" in args else ["--out", str(out)]  # a resume takes DIR's settings
    proc = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", *args, *where],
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
    # the CMA-ES maximiser takes ~0.1 s a suggestion: slow enough to kill between trials;
    # bo's kills fall in its 10 random starts and after them, bo-prior's in its model
    n, kills = (12, (3, 7, 11)) if algorithm == "bo" else (8, (2, 4, 6))
    args = [
        "learn",
        "--algorithm",
        algorithm,
        "--maximiser",
        "cmaes",
        "--trials",
        str(n),
        "--seed",
        "11",
        "--no-plot",
        "--quiet",
    ]
    cli(*args, "--out", str(tmp_path / "whole"))
    whole = trials(tmp_path / "whole")
    assert len(whole) == n
    out = tmp_path / "killed"
    killed_at = [_kill_after(args, out, kills[0])]
    for k in kills[1:]:
        killed_at.append(
            _kill_after(["learn", "--resume", str(out), "--quiet", "--no-plot"], out, k)
        )
    cli("learn", "--resume", str(out), "--quiet", "--no-plot")
    assert trials(out) == whole
    assert all(k < n for k in killed_at)  # each was killed before the end
    assert killed_at == sorted(killed_at) and killed_at[-1] > killed_at[0]  # and resumed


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
    assert "line 5: incomplete" in p.stderr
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


@pytest.mark.render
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
    assert "recommended gait, rendered" in p.stdout


@pytest.mark.render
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


# --- what a newcomer meets: every help, clear errors, one owner per run ---------------------


def _commands(parser, prefix=()):
    """Every command path of the parser: (), ("learn",), ("sim", "render"), ..."""
    import argparse

    yield prefix
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, (*prefix, name))


def test_help_of_every_command_and_subcommand():
    from tensegrity.cli.main import build_parser

    paths = list(_commands(build_parser()))
    assert ("drive",) in paths and ("sim", "render") in paths and ("journal", "repair") in paths
    for path in paths:
        for flag in ("--help", "-h"):
            p = cli(*path, flag, check=False)
            assert p.returncode == 0 and p.stdout.startswith("usage: tensegrity"), (path, p.stderr)
            assert "Traceback" not in p.stderr
    assert cli("--version").stdout.strip() == "tensegrity 0.1.0"


def test_help_and_version_import_no_numerical_library():
    # what makes --help slow is importing numpy, scipy, mujoco or matplotlib at start
    code = (
        "import sys\nfrom tensegrity.cli.main import main\n"
        "for a in (['--help'], ['--version'], ['learn', '--help']):\n"
        "    try:\n        main(a)\n    except SystemExit:\n        pass\n"
        "libs = ('numpy', 'scipy', 'mujoco', 'matplotlib')\n"
        "heavy = sorted(m for m in libs if m in sys.modules)\n"
        "print('HEAVY', heavy, file=sys.stderr)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV)
    assert "HEAVY []" in p.stderr, p.stderr


@pytest.mark.parametrize(
    "args,message",
    [
        ([], "the following arguments are required: V1, V2, V3"),
        (["0.1", "0.2"], "the following arguments are required: V3"),
        (["0.1", "0.2", "1.5"], "a speed must be in [0, 1], got 1.5"),
        (["0.1", "0.2", "nan"], "a speed must be in [0, 1], got nan"),
        (["-inf", "0.5", "0.5"], "argument V1: a speed must be in [0, 1], got -inf"),
        (["0.5", "-1e3", "0.5"], "argument V2: a speed must be in [0, 1], got -1e3"),
        (["0.5", "0.5", "-0.2", "--seconds", "2"], "V3: a speed must be in [0, 1], got -0.2"),
        (["0.1", "0.2", "0.3", "--seconds", "nan"], "--seconds must be in (0, 60], got nan"),
        (["0.1", "0.2", "0.3", "--seconds", "0"], "--seconds must be in (0, 60], got 0"),
        (["0.1", "0.2", "0.3", "--robot", "function:"], "'function:' needs a name"),
    ],
)
def test_drive_refuses_bad_input_in_one_line(args, message):
    p = cli("drive", *args, check=False)
    assert p.returncode == 2 and message in p.stderr, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr


def test_drive_explains_its_speed_and_takes_a_seed():
    a = cli("drive", "0.05", "1", "0.05", "--seed", "1").stdout
    b = cli("drive", "0.05", "1", "0.05", "--seed", "2").stdout
    assert "(distance / 3 s)" in a and "cm/s" in a and a != b
    p = cli("drive", "0.5", "0.5", "0.5", "--seed", "1").stdout
    assert "-0.00" not in p  # no negative zero


def test_out_that_cannot_be_a_run_directory_is_one_clear_line(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    locked = tmp_path / "ro"
    locked.mkdir()
    cases = [
        (tmp_path / "file", "it is a file"),
        (tmp_path / "file" / "run", "is below"),
        (tmp_path / "busy", "is not a run directory (it holds notes.txt)"),
    ]
    if os.geteuid() != 0:  # root may write anywhere
        locked.chmod(0o500)
        cases.append((locked / "run", "Permission denied"))
    for out, message in cases:
        p = cli(
            "learn", "--robot", "function:corners", "--trials", "1", "--out", str(out), check=False
        )
        assert p.returncode == 1 and message in p.stderr, (out, p.stderr)
        assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1
    assert (tmp_path / "busy" / "notes.txt").read_text() == "mine"
    assert sorted(os.listdir(tmp_path / "busy")) == ["notes.txt"]


def _small_run(out, trials=3, seed=4):
    return cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        str(trials),
        "--seed",
        str(seed),
        "--out",
        str(out),
        "--no-plot",
    )


def test_unusable_run_json_and_trials_file_are_errors_not_tracebacks(tmp_path):
    out = tmp_path / "r"
    _small_run(out)
    (out / "run.json").write_text("[]")
    p = cli("learn", "--resume", str(out), check=False)
    assert (
        p.returncode == 1 and "must hold a JSON object" in p.stderr and "Traceback" not in p.stderr
    )
    out2 = tmp_path / "r2"
    _small_run(out2)
    (out2 / "trials.jsonl").unlink()
    (out2 / "trials.jsonl").mkdir()
    p = cli("learn", "--resume", str(out2), check=False)
    assert p.returncode == 1 and "is a directory" in p.stderr and "Traceback" not in p.stderr


def test_resume_with_more_trials_keeps_the_new_target(tmp_path):
    out = tmp_path / "r"
    _small_run(out, trials=2)
    cli("learn", "--resume", str(out), "--trials", "4", "--no-plot")
    assert json.loads((out / "run.json").read_text())["settings"]["trials"] == 4
    p = cli("learn", "--resume", str(out), "--no-plot")
    assert "4 of 4 trials done" in p.stderr and len(trials(out)) == 4


def test_journal_keeps_every_complete_valid_line(tmp_path):
    out = tmp_path / "r"
    _small_run(out, trials=5)
    whole = trials(out)
    path = out / "trials.jsonl"
    # a valid last line that lost only its newline is a finished trial: kept, not run again
    path.write_bytes(path.read_bytes().rstrip(b"\n"))
    p = cli("learn", "--resume", str(out), "--no-plot")
    assert "5 of 5 trials done" in p.stderr and trials(out) == whole
    # a trailing blank line changes nothing
    path.write_bytes(path.read_bytes() + b"\n\n")
    p = cli("learn", "--resume", str(out), "--trials", "6", "--no-plot")
    assert p.returncode == 0 and len(trials(out)) == 6


@pytest.mark.parametrize(
    "line,message",
    [
        (b'{"x": 1}', "missing field(s) index, trial, status, wall_time"),
        (b"x", "not valid JSON"),
        (
            b'{"index":1,"trial":1,"x":[0,0,0],"speed_cm_s":null,"distance_cm":null,'
            b'"duration_s":null,"stopped_on_yaw":null,"status":"kept","wall_time":"t"}',
            "status 'kept' needs a speed_cm_s",
        ),
    ],
)
def test_a_bad_line_is_explained_with_its_number_and_the_repair(tmp_path, line, message):
    out = tmp_path / "r"
    _small_run(out, trials=3)
    path = out / "trials.jsonl"
    lines = path.read_bytes().splitlines()
    path.write_bytes(b"\n".join([lines[0], line, *lines[1:]]) + b"\n")
    p = cli("learn", "--resume", str(out), check=False)
    assert p.returncode == 1 and "line 2: " in p.stderr and message in p.stderr, p.stderr
    assert f"tensegrity journal repair {out}" in p.stderr and "Traceback" not in p.stderr
    check = cli("journal", "check", str(out), check=False)
    assert check.returncode == 1 and "line 2: " in check.stdout
    repaired = cli("journal", "repair", str(out))
    assert "kept 3 trials" in repaired.stdout and "set 1 line(s) aside" in repaired.stdout
    assert cli("journal", "check", str(out)).stdout.endswith("no problems\n")
    rejected = [json.loads(r) for r in (out / "trials.rejected.jsonl").read_text().splitlines()]
    assert rejected[0]["line"] == 2 and rejected[0]["text"] == line.decode()
    assert (out / "trials.jsonl.bak").exists()
    p = cli("learn", "--resume", str(out), "--trials", "4", "--no-plot")
    assert len(trials(out)) == 4


def test_interrupted_start_says_how_to_begin_again(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / ".lock").write_text("")
    (out / "run.json.tmp").write_text("{")
    p = cli("learn", "--resume", str(out), check=False)
    assert p.returncode == 1 and "stopped before it started" in p.stderr
    assert "start it afresh with the command that created it" in p.stderr
    _small_run(out, trials=2)  # that command works on the same directory
    assert len(trials(out)) == 2


def test_run_json_records_versions_and_refuses_edited_settings(tmp_path):
    out = tmp_path / "r"
    _small_run(out, trials=2)
    info = json.loads((out / "run.json").read_text())
    assert {"mujoco", "numpy", "scipy", "cma", "protocol", "firmware"} <= set(info["versions"])
    assert len(info["digest"]) == 64
    info["settings"]["seed"] = 99
    (out / "run.json").write_text(json.dumps(info))
    p = cli("learn", "--resume", str(out), check=False)
    assert p.returncode == 1 and "was edited after the run started" in p.stderr


def test_simulated_run_records_its_model(tmp_path):
    out = tmp_path / "r"
    cli("learn", "--trials", "1", "--seed", "1", "--out", str(out), "--no-plot", "--quiet")
    info = json.loads((out / "run.json").read_text())
    assert info["sim"]["variant"] == "intact" and "spring_stiffness" in info["sim"]["params"]


def test_two_processes_cannot_share_a_run(tmp_path):
    out = tmp_path / "r"
    args = [
        "learn",
        "--robot",
        "function:corners",
        "--maximiser",
        "cmaes",
        "--trials",
        "12",
        "--seed",
        "3",
        "--no-plot",
        "--quiet",
    ]
    first = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", *args, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + scaled(60)
        while time.monotonic() < deadline:
            if (out / "trials.jsonl").exists() and (out / "trials.jsonl").read_bytes():
                break
            time.sleep(0.01)
        p = cli("learn", "--resume", str(out), "--no-plot", check=False)
        assert p.returncode == 1 and "in use by another tensegrity process" in p.stderr
        assert f"pid {first.pid}" in p.stderr
    finally:
        first.wait(timeout=scaled(120))
    assert first.returncode == 0
    indices = [t["index"] for t in trials(out)]
    assert indices == list(range(12))
    cli("learn", "--resume", str(out), "--no-plot")  # free again once the first has finished


def test_quiet_prints_only_the_summary_and_remeasure_reports_fresh_noise(tmp_path):
    out = tmp_path / "r"
    p = cli(
        "learn",
        "--trials",
        "2",
        "--seed",
        "1",
        "--out",
        str(out),
        "--no-plot",
        "--quiet",
        "--remeasure",
        "3",
    )
    assert p.stderr == ""
    assert "re-measured on fresh noise" in p.stdout and "(mean +- sd of 3 trials)" in p.stdout
    assert len(json.loads((out / "summary.json").read_text())["remeasured_cm_s"]) == 3
    assert len(trials(out)) == 2  # re-measuring is not learning: the journal is unchanged


def test_render_best_on_a_function_says_it_does_nothing(tmp_path):
    p = cli(
        "learn",
        "--robot",
        "function:corners",
        "--trials",
        "1",
        "--out",
        str(tmp_path / "r"),
        "--no-plot",
        "--render-best",
    )
    assert "--render-best does nothing on function:corners" in p.stderr
    assert not (tmp_path / "r" / "best_gait.gif").exists()


@pytest.mark.parametrize("after_s", [0.0, 0.4, 0.8, 1.3, 2.5])
def test_ctrl_c_at_any_moment_is_one_clear_message(tmp_path, after_s):
    """Ctrl-C at moments after the command's own code started (`-X importtime` says when its
    main module was imported): a Ctrl-C within the interpreter's own start-up, before that,
    is CPython's to handle (a fatal error in init_import_site), and the moment a fixed sleep
    after the start lands at depends on how busy the machine is."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-X",
            "importtime",
            "-m",
            "tensegrity",
            "learn",
            "--seed",
            "1",
            "--out",
            str(tmp_path / "r"),
            "--no-plot",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    lines = []
    for line in proc.stderr:  # up to the import of the command's main module
        lines.append(line)
        if line.rstrip().endswith(" tensegrity.cli.main"):
            break
    time.sleep(after_s)
    proc.send_signal(signal.SIGINT)
    out, rest = proc.communicate(timeout=scaled(60))
    err = "".join(x for x in lines + rest.splitlines(True) if not x.startswith("import time:"))
    if proc.returncode == 0:  # it finished first: nothing to check
        return
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert "motors stopped" not in err  # a simulator has none


def test_sim_render_checks_every_option_before_any_work(tmp_path):
    for args, message in [
        (["--seconds", "0"], "--seconds must be in (0, 60], got 0"),
        (["--seconds", "-1"], "--seconds must be in (0, 60], got -1"),
        (["--seconds", "nan"], "--seconds must be in (0, 60], got nan"),
    ]:
        p = cli(
            "sim",
            "render",
            "--gait",
            "0",
            "1",
            "0",
            "--out",
            str(tmp_path / "g.gif"),
            *args,
            check=False,
        )
        assert p.returncode == 2 and message in p.stderr
    for out, message in [
        (tmp_path / "none" / "g.gif", "does not exist"),
        (tmp_path / "g", "must name a .gif file"),
    ]:
        t0 = time.monotonic()
        p = cli("sim", "render", "--gait", "0", "1", "0", "--out", str(out), check=False)
        assert p.returncode == 1 and message in p.stderr and "Traceback" not in p.stderr
        assert time.monotonic() - t0 < 10  # refused before a 3-s gait is simulated and drawn
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "sim",
            "render",
            "--gait",
            "0",
            "1",
            "0",
            "--out",
            str(tmp_path / "g.gif"),
        ],
        capture_output=True,
        text=True,
        env={**ENV, "MUJOCO_GL": "bogus"},
    )
    assert p.returncode == 1 and "MUJOCO_GL='bogus' is no rendering backend" in p.stderr
    assert "apt install libegl1" in p.stderr and p.stderr.count("\n") == 1


def test_physics_runs_with_no_gl_library_and_rendering_says_what_to_install(tmp_path):
    hide = Path(__file__).resolve().parents[2] / "tools" / "without_gl.sh"
    probe = subprocess.run([str(hide), "true"], capture_output=True, text=True)
    if probe.returncode == 3:
        pytest.skip(probe.stderr.strip())
    env = {**ENV, "MUJOCO_GL": "egl"}
    p = subprocess.run(
        [
            str(hide),
            sys.executable,
            "-m",
            "tensegrity",
            "learn",
            "--trials",
            "2",
            "--seed",
            "1",
            "--out",
            str(tmp_path / "r"),
            "--no-plot",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=scaled(300),
    )
    assert p.returncode == 0 and "recommended gait" in p.stdout, p.stderr
    p = subprocess.run(
        [
            str(hide),
            sys.executable,
            "-m",
            "tensegrity",
            "sim",
            "render",
            "--gait",
            "0",
            "1",
            "0",
            "--out",
            str(tmp_path / "g.gif"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=scaled(300),
    )
    assert (
        p.returncode == 1 and "offscreen rendering with MUJOCO_GL=egl is not possible" in p.stderr
    )
    assert "apt install libegl1" in p.stderr and p.stderr.count("\n") == 1


@pytest.mark.parametrize(
    "name", ["hartmann3", "corners", "branin", "ackley3", "rosenbrock3", "levy3", "far"]
)
def test_each_function_robot_gives_the_functions_own_values(tmp_path, name):
    # negative values included: Branin and Levy are negative everywhere, `far` near the corners
    from tensegrity.learn.functions import get_function

    out = tmp_path / "r"
    argv = [
        "learn",
        "--robot",
        f"function:{name}",
        "--algorithm",
        "random",
        "--trials",
        "6",
        "--seed",
        "3",
        "--out",
        str(out),
        "--no-plot",
        "--quiet",
    ]
    assert main(argv) == 0
    rows = trials(out)
    fn = get_function(name).fn
    assert len(rows) == 6
    for row in rows:
        assert row["speed_cm_s"] == pytest.approx(float(fn(np.array(row["x"]))[0]), rel=1e-12)
    if name in ("branin", "levy3"):
        assert all(row["speed_cm_s"] < 0 for row in rows)


def test_a_glitch_is_held_back_flagged_in_the_journal_and_the_summary_and_resumes_alike(
    tmp_path, monkeypatch, capsys
):
    # one reading of 1e6 cm/s (a tracker that jumped) must not steer the run
    import tensegrity.run as run_module
    from tensegrity.trial import FunctionTrials

    class Glitching(FunctionTrials):
        def run(self, x, attempt):
            result = super().run(x, attempt)
            if attempt == 5:
                return type(result)(1e6, 3e6, result.duration_s, False)
            return result

    monkeypatch.setattr(
        run_module, "open_trials", lambda robot, seed, model=None: Glitching("corners")
    )
    out = tmp_path / "r"
    args = ["--robot", "function:corners", "--seed", "2", "--no-plot", "--out", str(out)]
    assert main(["learn", *args, "--trials", "8"]) == 0
    assert main(["learn", "--resume", str(out), "--trials", "16", "--no-plot"]) == 0
    text = capsys.readouterr().out
    rows = trials(out)
    held = [r for r in rows if r["status"] == "suspect"]
    assert len(held) == 1 and held[0]["speed_cm_s"] == 1e6 and held[0]["index"] == 5
    assert "far above every earlier trial" in held[0]["error"]
    # the same gait re-run next, and it is data; the run has 16 data trials in 17 attempts
    assert rows[6]["x"] == held[0]["x"] and rows[6]["status"] == "kept"
    assert sum(r["status"] == "kept" for r in rows) == 16 and len(rows) == 17
    line = next(li for li in text.splitlines() if li.startswith("held back: "))
    assert "1000000.00 cm/s, far above every other trial" in line and "not data (a glitch)" in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["held_back"][0]["speed_cm_s"] == 1e6
    assert summary["held_back"][0]["confirmed"] is False
    assert summary["best_trial"]["speed_cm_s"] < 20 and summary["recommended"]["estimate_cm_s"] < 20
    # the uninterrupted run gives the same trials
    again = tmp_path / "again"
    assert main(["learn", *args[:-1], str(again), "--trials", "16"]) == 0
    assert [r["x"] for r in trials(again)] == [r["x"] for r in rows]
