"""benchmarks/amplitude_frontier.py: the search for the largest strut-end amplitudes within the
physical limits, journaled so that it replays, and its journals in docs/calibration."""

import json
import math
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import amplitude_frontier as frontier  # noqa: E402

TINY = ["--popsize", "2", "--seeds", "1", "--gaits", "1", "--jobs", "1"]


def _no_simulation(*args, **kwargs):
    raise AssertionError("a replayed candidate was simulated again")


def test_the_search_journals_every_candidate_and_validates_the_best(tmp_path, capsys):
    journal = tmp_path / "f.jsonl"
    args = ["--evaluations", "3", *TINY, "--journal", str(journal)]
    validate = ["--validate", "1", "--validation-gaits", "2", "--validation-seeds", "1"]
    assert frontier.main([*args, *validate]) == 0
    out = capsys.readouterr().out
    rows = [json.loads(x) for x in journal.read_text().splitlines()]
    assert len(rows) == 3
    for row in rows:
        fig = row["figures"]
        assert {"soft_amplitude_cm", "rigid_amplitude_cm", "sag_fraction"} <= set(fig)
        assert fig["soft_amplitude_cm"] > 0 and fig["rigid_amplitude_cm"] > 0
        settings = {"model": "v3", "seeds": 1, "gaits": 1, "popsize": 2, "search_seed": 0}
        assert row["settings"] == settings
        assert set(row["params"]) == {f[0] for f in frontier.FREE_BY_MODEL["v3"]}
    assert "3 candidates (1 seeds x 1 random gaits each)" in out
    within = [r for r in rows if frontier.within_limits(r["figures"])]
    assert f"{len(within)} keep the limits" in out

    # asked again, the same search replays its journal and simulates nothing
    before = journal.read_bytes()
    capsys.readouterr()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(frontier, "amplitude", _no_simulation)
        mp.setattr(frontier, "statics", _no_simulation)
        assert frontier.main([*args, "--resume", "--validate", "0"]) == 0
    assert journal.read_bytes() == before
    assert out.splitlines()[:2] == capsys.readouterr().out.splitlines()[:2]

    # a journal is continued only by the search that wrote it
    with pytest.raises(SystemExit, match="exists: continue it with --resume"):
        frontier.main(args)
    other = ["--evaluations", "3", *TINY[:4], "--gaits", "2", "--jobs", "1"]
    with pytest.raises(SystemExit, match="line 1 is not the candidate this search asks for"):
        frontier.main([*other, "--journal", str(journal), "--resume"])
    # nor one whose last line a stopped run left half written
    journal.write_bytes(before[:-40])
    with pytest.raises(SystemExit, match="line 3 is not a candidate .* remove that line"):
        frontier.main([*args, "--resume"])
    with pytest.raises(SystemExit, match="does not exist"):
        frontier.main([*args[:-1], str(tmp_path / "no" / "f.jsonl")])


def test_a_candidate_is_checked_as_the_physics_benchmark_checks_a_model():
    # model v3's own values: within the limits (docs/simulation.md: sag 0.040, worst damaged
    # height 0.78 over the 24 springs), re-scored on 2 random gaits and 1 story seed
    fig = frontier.check(("v3", {}, 2, 1))
    assert frontier.within_limits(fig)
    assert fig["sag_fraction"] == pytest.approx(0.040, abs=0.002)
    assert fig["damaged_height_ratio"] == pytest.approx(0.78, abs=0.01)
    assert fig["soft_amplitude_cm"] > 0 and fig["rigid_amplitude_cm"] > 0
    assert fig["intact_best_cm_s"] > 0 and 0 <= fig["yaw_stop_fraction"] <= 1
    row = frontier.line("unseen", fig)
    assert row.split()[0] == "unseen" and row.split()[7] == "yes"  # within the limits


def test_only_parameters_that_are_not_searched_can_be_held(capsys):
    with pytest.raises(SystemExit):
        frontier.main(["--set", "free_fraction=0.98"])
    assert "free_fraction is searched" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        frontier.main(["--set", "motor_offset=2"])
    assert "motor_offset must be < 1" in capsys.readouterr().err


@pytest.mark.parametrize("search", [0, 1])
def test_the_v3_frontier_journals_replay_as_the_searches_docs_name(
    tmp_path, search, capsys, monkeypatch
):
    # docs/simulation.md: `python benchmarks/amplitude_frontier.py --search-seed N`
    journal = ROOT / "docs" / "calibration" / f"model-v3-amplitude-frontier{search}.jsonl"
    copy = tmp_path / journal.name
    shutil.copy(journal, copy)
    monkeypatch.setattr(frontier, "amplitude", _no_simulation)
    monkeypatch.setattr(frontier, "statics", _no_simulation)
    argv = ["--search-seed", str(search), "--journal", str(copy), "--resume", "--validate", "0"]
    assert frontier.main(argv) == 0
    assert copy.read_bytes() == journal.read_bytes()
    rows = [json.loads(x) for x in journal.read_text().splitlines()]
    assert len(rows) == 120 and {r["settings"]["search_seed"] for r in rows} == {search}
    out = capsys.readouterr().out
    assert "120 candidates (2 seeds x 6 random gaits each)" in out


def test_a_journal_from_another_cpu_replays_where_its_values_differ_in_the_last_bit(tmp_path):
    # numpy's exp takes another SIMD path on another CPU: the same candidate, 1 ulp apart
    journal = tmp_path / "f.jsonl"
    args = ["--evaluations", "2", *TINY, "--journal", str(journal), "--validate", "0"]
    assert frontier.main(args) == 0
    rows = [json.loads(x) for x in journal.read_text().splitlines()]
    for row in rows:
        row["params"] = {k: math.nextafter(v, math.inf) for k, v in row["params"].items()}
    journal.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(frontier, "amplitude", _no_simulation)
        mp.setattr(frontier, "statics", _no_simulation)
        assert frontier.main([*args, "--resume"]) == 0
    # a value that differs by more is another candidate
    rows[0]["params"] = {k: v * 1.001 for k, v in rows[0]["params"].items()}
    journal.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(SystemExit, match="line 1 is not the candidate"):
        frontier.main([*args, "--resume"])
