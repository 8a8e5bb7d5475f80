import json

import pytest
from tensegrity.journal import TRIALS_FILE, Journal, JournalError, TrialRecord


def record(i, status="kept", speed=1.0):
    return TrialRecord(i, i, (0.1, 0.2, 0.3), speed, speed * 3, 3.0, False, status, "t")


def test_create_append_open(tmp_path):
    j = Journal.create(tmp_path / "run", {"settings": {"seed": 1}})
    for i in range(3):
        j.append(record(i))
    j.close()
    again = Journal.open(tmp_path / "run")
    assert again.records == j.records and again.warnings == []
    assert again.info["settings"] == {"seed": 1}
    lines = (tmp_path / "run" / TRIALS_FILE).read_text().splitlines()
    assert [json.loads(line)["index"] for line in lines] == [0, 1, 2]


def test_a_measured_doubt_and_turn_round_trip_and_their_absence_is_the_old_line():
    from dataclasses import replace

    plain = record(0)
    assert "distance_sd_cm" not in plain.to_json() and "turn_rad" not in plain.to_json()
    camera = replace(plain, distance_sd_cm=0.21, turn_rad=-0.4)
    line = json.loads(camera.to_json())
    assert line["distance_sd_cm"] == 0.21 and line["turn_rad"] == -0.4
    assert TrialRecord.from_dict(line) == camera
    assert TrialRecord.from_dict(json.loads(plain.to_json())) == plain
    with pytest.raises(ValueError, match="distance_sd_cm must be a finite number"):
        TrialRecord.from_dict({**line, "distance_sd_cm": "x"})


def test_record_values_by_status():
    assert record(0, "kept", 2.0).value == 2.0
    assert record(0, "zeroed", 2.0).value == 0.0
    assert record(0, "retried", 2.0).value is None
    with pytest.raises(JournalError, match="status"):
        record(0, "lost")


def test_half_written_last_line_is_reported_ignored_and_cut(tmp_path):
    j = Journal.create(tmp_path, {})
    for i in range(3):
        j.append(record(i))
    j.close()
    path = tmp_path / TRIALS_FILE
    good = path.read_bytes()
    path.write_bytes(good + record(3).to_json().encode()[:25])
    again = Journal.open(tmp_path)
    assert len(again.records) == 3
    assert len(again.warnings) == 1 and "line 4: incomplete" in again.warnings[0]
    assert path.read_bytes() == good
    again.append(record(3))
    again.close()
    assert len(Journal.open(tmp_path).records) == 4


def test_corrupt_line_in_the_middle_is_an_error(tmp_path):
    j = Journal.create(tmp_path, {})
    for i in range(3):
        j.append(record(i))
    j.close()
    path = tmp_path / TRIALS_FILE
    lines = path.read_text().splitlines(keepends=True)
    lines[1] = "{garbage\n"
    path.write_text("".join(lines))
    with pytest.raises(JournalError, match="line 2: not valid JSON"):
        Journal.open(tmp_path)


def test_existing_run_is_not_overwritten_and_missing_run_is_explained(tmp_path):
    Journal.create(tmp_path, {}).close()
    with pytest.raises(JournalError, match="already holds a run"):
        Journal.create(tmp_path, {})
    with pytest.raises(JournalError, match="run.json is missing"):
        Journal.open(tmp_path / "nope")


def test_out_of_order_append_refused(tmp_path):
    j = Journal.create(tmp_path, {})
    with pytest.raises(JournalError, match="index 2, expected 0"):
        j.append(record(2))


def test_one_process_at_a_time_owns_a_run(tmp_path):
    from tensegrity.journal import JournalBusy

    j = Journal.create(tmp_path / "run", {"settings": {"seed": 1}})
    with pytest.raises(JournalBusy, match=r"in use by another tensegrity process \(pid \d+"):
        Journal.open(tmp_path / "run")
    j.close()
    with Journal.open(tmp_path / "run") as again:
        assert again.records == []


def test_valid_last_line_without_newline_is_kept_and_mended(tmp_path):
    with Journal.create(tmp_path, {}) as j:
        for i in range(2):
            j.append(record(i))
    path = tmp_path / TRIALS_FILE
    path.write_bytes(path.read_bytes().rstrip(b"\n"))
    with Journal.open(tmp_path) as again:
        assert len(again.records) == 2 and again.warnings == []
    assert path.read_bytes().endswith(b"}\n")


def test_repair_keeps_every_valid_trial_even_duplicated_indices(tmp_path):
    from tensegrity.journal import check, repair

    with Journal.create(tmp_path, {}) as j:
        for i in range(3):
            j.append(record(i))
    path = tmp_path / TRIALS_FILE
    lines = path.read_text().splitlines()
    # a second process measured trials 1 and 2 again (its own speeds), and a line was garbled
    other = [
        TrialRecord(i, i, (0.4, 0.5, 0.6), 2.0, 6.0, 3.0, False, "kept", "u").to_json()
        for i in (1, 2)
    ]
    path.write_text("\n".join([*lines, other[0], "{oops", other[1]]) + "\n")
    problems = check(tmp_path)
    assert any("index 1 again" in p for p in problems) and any("line 5" in p for p in problems)
    report = repair(tmp_path)
    assert (report.kept, report.rejected) == (5, 1)
    with Journal.open(tmp_path) as again:
        assert [r.index for r in again.records] == [0, 1, 2, 3, 4]
        assert [r.trial for r in again.records] == [0, 1, 2, 3, 4]
    assert check(tmp_path) == []
    assert repair(tmp_path).backup is None  # nothing left to repair


def test_a_line_written_twice_is_one_trial(tmp_path):
    from tensegrity.journal import REJECTED_FILE, check, repair

    with Journal.create(tmp_path, {}) as j:
        for i in range(3):
            j.append(record(i))
    path = tmp_path / TRIALS_FILE
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], lines[1], lines[1], lines[2], lines[1]]) + "\n")
    assert [p for p in check(tmp_path) if "a copy of the trial of index 1" in p] != []
    report = repair(tmp_path)
    assert (report.kept, report.rejected, report.renumbered) == (3, 2, 0)
    with Journal.open(tmp_path) as again:
        assert again.records == [record(i) for i in range(3)]
    rejected = (tmp_path / REJECTED_FILE).read_text()
    assert rejected.count("a copy of line 2 (the same trial twice)") == 2


def test_settings_digest_ignores_only_the_trial_count():
    from tensegrity.journal import settings_digest

    a = {"settings": {"seed": 1, "trials": 30}, "profile": {"kappa": 0.2}}
    assert settings_digest(a) == settings_digest({**a, "settings": {"seed": 1, "trials": 60}})
    assert settings_digest(a) != settings_digest({**a, "settings": {"seed": 2, "trials": 30}})
