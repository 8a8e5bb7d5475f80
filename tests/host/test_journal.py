import json

import pytest
from tensegrity.journal import TRIALS_FILE, Journal, JournalError, TrialRecord


def record(i, status="kept", speed=1.0):
    return TrialRecord(i, i, (0.1, 0.2, 0.3), speed, speed * 3, 3.0, False, status, "t")


def test_create_append_open(tmp_path):
    j = Journal.create(tmp_path / "run", {"settings": {"seed": 1}})
    for i in range(3):
        j.append(record(i))
    again = Journal.open(tmp_path / "run")
    assert again.records == j.records and again.warnings == []
    assert again.info["settings"] == {"seed": 1}
    lines = (tmp_path / "run" / TRIALS_FILE).read_text().splitlines()
    assert [json.loads(line)["index"] for line in lines] == [0, 1, 2]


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
    path = tmp_path / TRIALS_FILE
    good = path.read_bytes()
    path.write_bytes(good + record(3).to_json().encode()[:25])
    again = Journal.open(tmp_path)
    assert len(again.records) == 3
    assert len(again.warnings) == 1 and "line 4 is incomplete" in again.warnings[0]
    assert path.read_bytes() == good
    again.append(record(3))
    assert len(Journal.open(tmp_path).records) == 4


def test_corrupt_line_in_the_middle_is_an_error(tmp_path):
    j = Journal.create(tmp_path, {})
    for i in range(3):
        j.append(record(i))
    path = tmp_path / TRIALS_FILE
    lines = path.read_text().splitlines(keepends=True)
    lines[1] = "{garbage\n"
    path.write_text("".join(lines))
    with pytest.raises(JournalError, match="line 2 is corrupt"):
        Journal.open(tmp_path)


def test_existing_run_is_not_overwritten_and_missing_run_is_explained(tmp_path):
    Journal.create(tmp_path, {})
    with pytest.raises(JournalError, match="already holds a run"):
        Journal.create(tmp_path, {})
    with pytest.raises(JournalError, match="run.json is missing"):
        Journal.open(tmp_path / "nope")


def test_out_of_order_append_refused(tmp_path):
    j = Journal.create(tmp_path, {})
    with pytest.raises(JournalError, match="index 2, expected 0"):
        j.append(record(2))
