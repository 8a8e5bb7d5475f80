"""Campaigns, their statistics, figures and report; resume after SIGKILL; the same results
whatever runs them (1 or 2 processes, a dask LocalCluster)."""

import contextlib
import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tensegrity.experiments.campaign import (
    CampaignError,
    load_campaign,
    parse_campaign,
    replicate_seed,
)
from tensegrity.experiments.report import collect, write_report
from tensegrity.experiments.runner import CampaignRun, default_executor
from tensegrity.experiments.stats import mann_whitney, performance_profile, stars, summarise

from tests.timing import scaled

SMALL = """
name = "small"
seed = 3
replicates = 3
trials = 5
remeasure = 2
[[condition]]
name = "bo-prior/corners"
robot = "function:corners"
paper = [11.5, 8.1, 13.7]
[[condition]]
name = "random/corners"
robot = "function:corners"
algorithm = "random"
[[condition]]
name = "bo/hartmann"
robot = "function:hartmann3"
algorithm = "bo"
profile = "modern"
[amplitude]
robots = ["sim:rigid"]
gaits = 4
"""


def small(tmp_path, **changes):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    c = load_campaign(path)
    return c.with_(**changes) if changes else c


def results(directory):
    """Every job's stored result, without what depends on the machine (cpu time)."""
    out = {}
    for p in sorted(Path(directory).rglob("summary.json")):
        d = json.loads(p.read_text())
        d.pop("cpu_s")
        d.pop("time_s")
        out[str(p.relative_to(directory))] = d
    for p in sorted(Path(directory).rglob("chunk*.json")):
        out[str(p.relative_to(directory))] = json.loads(p.read_text())
    return out


def test_summary_percentiles_and_mann_whitney_against_scipy():
    from scipy.stats import mannwhitneyu

    x = [3.1, 0.4, 2.2, 9.5, 5.0, 7.7, 1.9]
    s = summarise(x)
    assert s.median == 3.1 and s.n == 7
    np.testing.assert_allclose([s.p5, s.p95], np.percentile(x, [5, 95]))
    # the textbook case: two samples with no overlap, U = 0, exact two-sided p = 2/252
    t = mann_whitney("a", [1, 2, 3, 4, 5], "b", [6, 7, 8, 9, 10])
    assert t.u == 0 and math.isclose(t.p, 2 / 252) and t.stars == "**"
    rng = np.random.default_rng(0)
    a, b = rng.normal(0, 1, 20), rng.normal(0.8, 1, 20)
    ref = mannwhitneyu(a, b, alternative="two-sided")
    t = mann_whitney("a", a, "b", b)
    assert (t.u, t.p) == (ref.statistic, ref.pvalue)
    assert [stars(p) for p in (0.2, 0.05, 0.01, 0.001, 0.0001, 1e-9)] == [
        "n.s.",
        "*",
        "**",
        "***",
        "****",
        "****",
    ]


def test_performance_profile_of_a_known_function():
    bins = 25
    c = (np.arange(bins) + 0.5) / bins  # 0.3 is a bin centre (k = 7)
    X = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    y = X[:, 0] + 2 * X[:, 1] - (X[:, 2] - 0.3) ** 2
    p = performance_profile(X, y, bins)
    v1, v2 = np.meshgrid(c, c, indexing="ij")
    np.testing.assert_allclose(p[0], v1 + 2 * v2)  # best over v3 at 0.3
    # (v1, v3): the best over v2 is at its largest bin centre
    np.testing.assert_allclose(p[1], c[:, None] + 2 * c.max() - (c[None, :] - 0.3) ** 2)
    assert np.isnan(performance_profile(X[:1], y[:1], bins)[0]).sum() == bins * bins - 1


def test_campaign_files_are_checked_with_clear_errors(tmp_path):
    paper = load_campaign("paper")
    assert [c.name for c in paper.conditions] == [
        "random/intact",
        "bo/intact",
        "bo-prior/intact",
        "bo-prior/rigid",
        "bo-prior/damaged",
    ]
    assert paper.replicates == 20 and paper.trials == 30 and paper.amplitude_gaits == 50
    for text, message in [
        ('name = "x"\n', "at least one [[condition]]"),
        ('name = "x"\n[[condition]]\nname = "a"\nrobot = "mars"\n', "unknown robot 'mars'"),
        (
            'name = "x"\nreplicates = 0\n[[condition]]\nname = "a"\nrobot = "sim:intact"\n',
            "replicates must be an integer >= 1",
        ),
        ('name = "x"\nspeed = 1\n', "unknown key(s) speed"),
    ]:
        import tomllib

        with pytest.raises(CampaignError, match=re.escape(message)):
            parse_campaign(tomllib.loads(text))
    with pytest.raises(CampaignError, match="no campaign 'nope'"):
        load_campaign("nope")


def test_seeds_depend_only_on_campaign_condition_and_replicate():
    a = replicate_seed(2018, "bo/intact", 3)
    assert a == replicate_seed(2018, "bo/intact", 3)
    assert (
        len(
            {
                a,
                replicate_seed(2018, "bo/intact", 4),
                replicate_seed(2019, "bo/intact", 3),
                replicate_seed(2018, "random/intact", 3),
            }
        )
        == 4
    )


def test_report_of_a_small_campaign_holds_its_numbers(tmp_path):
    campaign = small(tmp_path)
    run = CampaignRun.create(campaign, tmp_path / "c")
    with default_executor(2) as ex:
        run.run(ex)
    paths = write_report(run.directory)
    out = paths["directory"]
    for stem in (
        "speed",
        "learning_curves",
        "profiles_function_corners",
        "profiles_prior",
        "amplitude",
    ):
        assert (out / f"{stem}.png").read_bytes()[:4] == b"\x89PNG"
        assert b"<svg" in (out / f"{stem}.svg").read_bytes()[:500]
    md = paths["markdown"].read_text()
    data = collect(run)
    for name, d in data.items():
        best = summarise(d.values("best_trial_cm_s"))
        remeasured = summarise(d.values("remeasured_mean_cm_s"))
        row = next(line for line in md.splitlines() if line.startswith(f"| {name} |"))
        assert best.text(1) in row and remeasured.text(1) in row
    row = next(line for line in md.splitlines() if line.startswith("| bo-prior/corners |"))
    assert "11.5 [8.1, 13.7]" in row  # the paper's figure beside the condition's own
    assert "Mann-Whitney" in md and "data:image/png;base64," in paths["html"].read_text()
    assert len(data["random/corners"].summaries) == 3
    # trials to reach 90% of the best re-measured speed on function:corners, counted by hand
    corners = ["bo-prior/corners", "random/corners"]
    best = max(v for n in corners for v in data[n].values("remeasured_mean_cm_s"))
    for n in corners:
        reached = [
            next((i + 1 for i, v in enumerate(s["curve_cm_s"]) if v >= 0.9 * best), None)
            for s in data[n].summaries
        ]
        got = sum(r is not None for r in reached)
        assert f"| function:corners | {n} | {best:.2f} | {got} of 3 |" in md
    assert not any(
        line.startswith("| function:hartmann3 | bo/hartmann |") for line in md.splitlines()
    )
    assert "Mann-Whitney U tests (trials to reach)" in md


def test_trials_to_reach_counts_from_one_and_says_never():
    from tensegrity.experiments.report import trials_to_reach

    assert trials_to_reach([1.0, 2.0, 5.0, 5.0], 4.5) == 3
    assert trials_to_reach([5.0], 5.0) == 1
    assert trials_to_reach([1.0, 2.0], 4.5) is None


def test_the_same_results_with_one_or_two_processes_and_on_a_dask_cluster(tmp_path):
    campaign = small(tmp_path, replicates=2)
    directories = []
    for workers in (1, 2):
        run = CampaignRun.create(campaign, tmp_path / f"w{workers}")
        with default_executor(workers) as ex:
            run.run(ex)
        directories.append(run.directory)
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        run = CampaignRun.create(campaign, tmp_path / "dask")
        run.run(client.get_executor())
        directories.append(run.directory)
    first = results(directories[0])
    assert len(first) == 3 * 2 + 1
    for d in directories[1:]:
        assert results(d) == first


def test_a_campaign_killed_with_sigkill_resumes_to_the_same_results(tmp_path):
    campaign_file = tmp_path / "small.toml"
    campaign_file.write_text(SMALL)
    whole = tmp_path / "whole"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "experiment",
            str(campaign_file),
            "--out",
            str(whole),
            "--workers",
            "1",
            "--no-report",
            "--quiet",
        ],
        check=True,
        timeout=600,
    )
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "experiment",
            str(campaign_file),
            "--out",
            str(killed),
            "--workers",
            "1",
            "--no-report",
            "--quiet",
        ],
        start_new_session=True,
    )
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list(killed.rglob("summary.json"))) < 3:
        time.sleep(0.02)
    import os

    os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its worker processes
    proc.wait()
    assert len(list(killed.rglob("summary.json"))) < 9  # it really was cut short
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "experiment",
            "--resume",
            str(killed),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert results(killed) == results(whole)
    assert (killed / "report" / "report.md").exists()


def test_the_built_in_campaigns_load():
    from tensegrity.experiments.campaign import builtin_campaigns

    assert builtin_campaigns() == ["paper", "resilience"]
    resilience = load_campaign("resilience")
    assert resilience.replicates == 20 and resilience.trials == 30
    by_name = {c.name: c for c in resilience.conditions}
    for robot in ("damaged", "rigid"):
        assert by_name[f"{robot}/corners"].prior is None
        assert by_name[f"{robot}/sim-map"].prior == "sim:intact"
        assert by_name[f"{robot}/intact-run"].prior_from == "intact/corners"
    assert {c.profile for c in resilience.conditions} == {"modern"}


def _running(pid: str) -> bool:
    """Whether a process exists and is not a zombie waiting to be reaped."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_sigterm_to_a_campaign_stops_its_workers_too(tmp_path):
    import os

    campaign_file = tmp_path / "small.toml"
    campaign_file.write_text(SMALL)
    out = tmp_path / "c"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", "experiment", str(campaign_file), "--out", str(out)]
        + ["--workers", "2", "--no-report", "--quiet"],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not list(out.rglob("summary.json")):
            time.sleep(0.02)
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        assert len(children) >= 2  # the two workers (and multiprocessing's resource tracker)
        os.kill(proc.pid, signal.SIGTERM)  # the campaign's process alone, as kill would
        _, err = proc.communicate(timeout=scaled(30))
        assert proc.returncode == 143 and f"--resume {out}" in err
        deadline = time.monotonic() + scaled(10)
        alive = children
        while alive and time.monotonic() < deadline:
            alive = [c for c in alive if _running(c)]
            time.sleep(0.05)
        assert alive == [], "worker processes outlived the campaign"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    p = subprocess.run(
        [sys.executable, "-m", "tensegrity", "experiment", "--resume", str(out), "--no-report"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert len(list(out.rglob("summary.json"))) == 9
