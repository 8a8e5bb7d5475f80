"""What a new user hits in the first hours, each through the real command: bad robot files,
refused options, a board that writes its own robot file, live runs and campaigns that cannot
be taken over, duplicated journal lines, and figures a reader can compare."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tensegrity.journal import Journal, new_directory
from tensegrity.robots import FUNCTIONS

from tests.firmware.virtual import free_port
from tests.timing import scaled

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def cli(*args, cwd=None, timeout=300, extra=()):
    return subprocess.run(
        [sys.executable, *extra, "-m", "tensegrity", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=ENV,
        timeout=scaled(timeout),
    )


def one_error_line(p):
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    return p.returncode == 1 and len(lines) == 1 and "Traceback" not in p.stderr


# robot files ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "robot, key, found",
    [
        ('kind = "qik"\nport = "x"\nbaud = "fast"\n', "[robot] baud", "a string 'fast'"),
        ('kind = "qik"\nport = "x"\ntimeout_s = "x"\n', "[robot] timeout_s", "a string 'x'"),
        ('kind = "strut"\nport = 7777\n', "[robot] port", "an integer 7777"),
        ('kind = "qik"\nport = "x"\nmotors = "abc"\n', "[robot] motors", "a string 'abc'"),
        ('kind = "strut"\nport = "x"\nbaud = "fast"\n', "[robot] baud", "a string 'fast'"),
    ],
)
def test_a_bad_robot_file_is_one_line_said_before_the_numerics_import(tmp_path, robot, key, found):
    path = tmp_path / "rig.toml"
    path.write_text("[robot]\n" + robot)
    for command in (["drive", "--robot", str(path), "0.5", "0.5", "0.5"], ["learn"]):
        if command == ["learn"]:
            command = ["learn", "--robot", str(path), "--out", str(tmp_path / "r")]
        p = cli(*command, extra=("-X", "importtime"))
        err = "\n".join(line for line in p.stderr.splitlines() if "import time:" not in line)
        assert p.returncode == 1 and "Traceback" not in err, err
        assert f"{path}: {key}: expected" in err and f"found {found}" in err, err
        imported = {line.split("|")[-1].strip() for line in p.stderr.splitlines() if "|" in line}
        assert "numpy" not in imported and "scipy" not in imported
    assert not (tmp_path / "r").exists()


def test_a_missing_robot_file_is_said_before_the_numerics_import(tmp_path):
    p = cli("learn", "--robot", str(tmp_path / "nothere.toml"), extra=("-X", "importtime"))
    assert p.returncode == 1 and "nothere.toml does not exist" in p.stderr
    assert "numpy" not in {line.split("|")[-1].strip() for line in p.stderr.splitlines()}


def test_the_readme_walkthrough_without_hardware_works_as_written(tmp_path):
    """tensegrity sim board writes board.toml; tensegrity learn --robot board.toml learns
    through it; the file's own hint for the IMU tracker, followed, gives a valid file."""
    port = free_port()
    board = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", "sim", "board", "--listen", f"tcp://127.0.0.1:{port}"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        line = ""
        deadline = time.monotonic() + scaled(60)
        while "wrote board.toml" not in line and time.monotonic() < deadline:
            line = board.stdout.readline()
            assert line or board.poll() is None, board.stderr.read()
        assert "tensegrity learn --robot board.toml" in line
        p = cli(
            "learn", "--robot", "board.toml", "--trials", "2", "--seed", "1", "--no-plot",
            "--quiet", "--out", "run", cwd=tmp_path,
        )  # fmt: skip
        assert p.returncode == 0, p.stderr
        assert "best trial:" in p.stdout
        text = (tmp_path / "board.toml").read_text()
        # the hint: replace the tracker's two lines with kind = "imu"
        hint = 'replace\n# the two lines below with the one line: kind = "imu"'
        assert hint in text
        world = next(li for li in text.splitlines() if li.startswith("url"))
        imu = text.replace(f'[tracker]\nkind = "world"\n{world}\n', '[tracker]\nkind = "imu"\n')
        assert imu != text
        from tensegrity.config import load

        (tmp_path / "imu.toml").write_text(imu)
        assert load(tmp_path / "imu.toml")["tracker"] == {"kind": "imu"}
    finally:
        board.send_signal(signal.SIGINT)
        board.communicate(timeout=scaled(30))
    assert board.returncode == 0


def test_sim_board_keeps_a_robot_file_it_did_not_write(tmp_path):
    (tmp_path / "board.toml").write_text("# mine\n")
    p = cli("sim", "board", cwd=tmp_path)
    assert one_error_line(p) and "was not written by tensegrity sim board" in p.stderr
    assert (tmp_path / "board.toml").read_text() == "# mine\n"


# options that were taken silently ------------------------------------------------------------


def test_a_prior_with_an_algorithm_that_has_none_is_refused(tmp_path):
    p = cli("learn", "--robot", "function:corners", "--prior", "corners", "--algorithm", "bo",
            "--out", str(tmp_path / "r"))  # fmt: skip
    assert one_error_line(p) and "needs --algorithm bo-prior" in p.stderr, p.stderr


def test_a_run_cannot_be_shortened_on_resume(tmp_path):
    out = tmp_path / "r"
    args = ("--robot", "function:corners", "--seed", "1", "--no-plot", "--quiet")
    assert cli("learn", *args, "--trials", "5", "--out", str(out)).returncode == 0
    p = cli("learn", "--resume", str(out), "--trials", "2", "--no-plot")
    assert one_error_line(p) and "has 5 trials done already" in p.stderr, p.stderr
    assert json.loads((out / "run.json").read_text())["settings"]["trials"] == 5


def test_calibrate_resume_of_a_missing_file_is_refused(tmp_path):
    p = cli("sim", "calibrate", "--resume", "--out", str(tmp_path / "missing.json"))
    assert one_error_line(p) and "no calibration to continue" in p.stderr, p.stderr
    assert not (tmp_path / "missing.json").exists()


def test_experiment_out_that_is_a_file_is_one_clear_line(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    p = cli("experiment", "paper", "--out", str(f))
    assert one_error_line(p) and "it is a file" in p.stderr, p.stderr


# runs and campaigns held by a live process ---------------------------------------------------


def test_a_run_held_by_a_live_process_says_who_holds_it(tmp_path):
    out = tmp_path / "r"
    held = Journal.create(out, {"settings": {"robot": "function:corners"}})
    try:
        p = cli("learn", "--robot", "function:corners", "--out", str(out))
        assert one_error_line(p), p.stderr
        assert f"pid {os.getpid()}" in p.stderr and "--resume" not in p.stderr, p.stderr
    finally:
        held.close()


def test_runs_started_in_the_same_second_get_their_own_directories(tmp_path):
    a = new_directory(tmp_path / "runs", "20261217-101500-bo-prior-seed5")
    b = new_directory(tmp_path / "runs", "20261217-101500-bo-prior-seed5")
    assert a != b and a.is_dir() and b.is_dir() and b.name.endswith("-2")
    args = ["learn", "--robot", "function:corners", "--trials", "3", "--seed", "5", "--no-plot"]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "tensegrity", *args, "--quiet"],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=scaled(120)) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    dirs = [line.split(": ", 1)[1] for o, _ in outs for line in o.splitlines()
            if line.startswith("run directory:")]  # fmt: skip
    assert len(set(dirs)) == 2


LONG = """
name = "long"
seed = 1
replicates = 40
trials = 30
[[condition]]
name = "bo-prior/corners"
robot = "function:corners"
"""


def test_a_live_campaign_cannot_be_taken_over_and_its_report_says_it_is_incomplete(tmp_path):
    (tmp_path / "long.toml").write_text(LONG)
    out = tmp_path / "c"
    first = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", "experiment", str(tmp_path / "long.toml")]
        + ["--out", str(out), "--workers", "1", "--quiet", "--no-report"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + scaled(120)
        while time.monotonic() < deadline and not list(out.rglob("summary.json")):
            assert first.poll() is None, first.stderr.read()
            time.sleep(0.05)
        p = cli("experiment", "--resume", str(out), "--workers", "1")
        assert one_error_line(p), p.stderr
        assert f"being run by another tensegrity experiment (pid {first.pid}" in p.stderr
        r = cli("report", str(out))
        assert r.returncode == 0, r.stderr
        assert "incomplete:" in r.stderr and f"still running (pid {first.pid}" in r.stderr
        report = (out / "report" / "report.md").read_text()
        assert "**Incomplete:" in report and "of 40 replicates finished" in report
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=scaled(60))
    r = cli("report", str(out))
    assert "continue it with tensegrity experiment --resume" in r.stderr, r.stderr


# the journal -------------------------------------------------------------------------------


def test_a_duplicated_line_is_one_trial_and_the_resumed_run_is_the_uninterrupted_one(tmp_path):
    args = ("--robot", "function:hartmann3", "--algorithm", "bo", "--seed", "2", "--no-plot")
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert cli("learn", *args, "--trials", "12", "--out", str(whole), "--quiet").returncode == 0
    assert cli("learn", *args, "--trials", "10", "--out", str(cut), "--quiet").returncode == 0
    trials = cut / "trials.jsonl"
    lines = trials.read_text().splitlines(keepends=True)
    trials.write_text("".join(lines[:9] + [lines[8]] + lines[9:]))  # line 9, byte for byte
    check = cli("journal", "check", str(cut))
    assert check.returncode == 1 and "a copy of the trial of index 8" in check.stdout
    p = cli("journal", "repair", str(cut))
    assert p.returncode == 0 and "kept 10 trials (0 renumbered), set 1 line(s) aside" in p.stdout
    assert cli("learn", "--resume", str(cut), "--trials", "12", "--quiet").returncode == 0

    def xs(d):
        return [json.loads(line)["x"] for line in (d / "trials.jsonl").read_text().splitlines()]

    assert xs(cut) == xs(whole)


# figures and docs ----------------------------------------------------------------------------


def _figure_of(monkeypatch, draw):
    """The matplotlib figure a drawing function makes (it closes it when it saves)."""
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "close", lambda *a, **k: None)
    before = set(plt.get_fignums())
    draw()
    (number,) = set(plt.get_fignums()) - before
    return plt.figure(number)


def test_the_learning_curve_counts_trials_in_whole_numbers(tmp_path, monkeypatch):
    from tensegrity.experiments.figures import learning_curve_png
    from tensegrity.journal import TrialRecord

    records = [
        TrialRecord(0, 0, (0.5, 0.5, 0.5), 2.0, 6.0, 3.0, False, "kept", "t"),
        TrialRecord(1, 1, (0.1, 0.5, 0.5), 3.0, 9.0, 3.0, False, "kept", "t"),
    ]
    fig = _figure_of(monkeypatch, lambda: learning_curve_png(records, tmp_path / "c.png"))
    fig.canvas.draw()
    ticks = [t for t in fig.axes[0].get_xticks() if 0.5 <= t <= 2.5]
    assert ticks and all(float(t).is_integer() for t in ticks), ticks


def test_the_box_plots_show_the_paper_s_values_beside_the_boxes(tmp_path, monkeypatch):
    from tensegrity.experiments import figures

    groups = {"best trial": {"a": [1.0, 2.0, 3.0], "b": [4.0, 5.0, 6.0]}}
    paper = {"a": (11.5, 8.1, 13.7)}
    fig = _figure_of(
        monkeypatch,
        lambda: figures.box_plots(groups, figures.colours(["a", "b"]), tmp_path, "s", paper),
    )
    ax = fig.axes[0]
    _, labels = ax.get_legend_handles_labels()
    assert labels == [figures.PAPER_LABEL]
    assert ax.get_ylim()[1] >= 13.7  # the paper's 95th percentile is on the plot


def test_the_readme_names_every_test_function_the_help_lists():
    readme = (ROOT / "README.md").read_text()
    missing = [f for f in FUNCTIONS if f"function:{f}" not in readme]
    assert not missing, f"README.md does not name {missing}"
