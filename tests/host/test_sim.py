"""The MuJoCo robot: geometry, determinism, settling, variants, the yaw stop, the learning loop."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from tensegrity.run import LearningRun, RunSettings
from tensegrity.sim.model import SimParams, build_mjcf, nodes, springs
from tensegrity.sim.models import default_params
from tensegrity.sim.robot import SimRobot, planar_yaw, record


@pytest.fixture(scope="module")
def intact():
    return SimRobot("intact", seed=3)


def test_tr6_geometry():
    p = nodes(0.094)
    lengths = np.linalg.norm(p[0::2] - p[1::2], axis=1)
    np.testing.assert_allclose(lengths, 0.094)
    s = springs(0.094)
    assert len(s) == 24
    degree = np.bincount(np.array(s).ravel(), minlength=12)
    assert np.all(degree == 4)
    d = [np.linalg.norm(p[i] - p[j]) for i, j in s]
    np.testing.assert_allclose(d, math.sqrt(6) / 4 * 0.094)


def test_variants_are_built_as_described():
    import mujoco

    m = {
        v: mujoco.MjModel.from_xml_string(build_mjcf(SimParams(), v))
        for v in ("intact", "damaged", "rigid")
    }
    assert m["intact"].ntendon == 24 and m["damaged"].ntendon == 23 and m["rigid"].ntendon == 0
    assert m["intact"].nu == m["rigid"].nu == 3
    p = SimParams()
    for model in m.values():
        assert model.body_subtreemass[0] == pytest.approx(
            6 * p.strut_mass + 3 * (p.motor_mass + p.eccentric_mass_g * 1e-3), rel=1e-6
        )
    with pytest.raises(ValueError, match="unknown variant"):
        build_mjcf(SimParams(), "broken")
    with pytest.raises(ValueError, match="damaged_spring"):
        SimParams(damaged_spring=24)
    with pytest.raises(ValueError, match="friction"):
        SimParams(friction=-1)


def test_same_seed_and_attempt_same_trial_bit_for_bit(intact):
    x = np.array([0.05, 1.0, 0.05])
    a = intact.trial(x, 7)
    b = SimRobot("intact", seed=3).trial(x, 7)
    assert a.result == b.result and np.array_equal(a.yaw_rad, b.yaw_rad)
    c = intact.trial(x, 8)
    assert c.result != a.result


def test_settled_shape_is_still_with_motors_off(intact):
    intact._place(np.random.default_rng(0))
    start = intact.markers()
    intact.stop()
    intact._step(2.0)
    drift_m_s = np.linalg.norm(intact.markers().mean(0) - start.mean(0)) / 2.0
    assert drift_m_s < 0.001


def test_stopped_motors_do_not_move_the_robot(intact):
    r = intact.trial(np.array([0.5, 0.5, 0.5]), 0).result
    assert r.speed_cm_s < 0.1 and not r.stopped_on_yaw and r.duration_s == pytest.approx(3.0)


def test_damaged_and_rigid_differ_from_intact(intact):
    damaged = SimRobot("damaged", seed=3)
    rigid = SimRobot("rigid", seed=3)

    def shape(robot):
        p = robot.markers()
        return np.sort(np.linalg.norm(p[:, None] - p[None], axis=-1).ravel())

    assert not np.allclose(shape(damaged), shape(intact), atol=1e-3)
    # model v2's rigid replica has the soft robot's loaded shape (v1's had the ideal one)
    intact.place_for(0)
    intact.stop()
    np.testing.assert_allclose(shape(rigid), shape(intact), atol=2e-3)
    ideal = nodes(0.094)
    ideal_shape = np.sort(np.linalg.norm(ideal[:, None] - ideal[None], axis=-1).ravel())
    v1 = SimRobot("rigid", SimParams(), seed=3)
    np.testing.assert_allclose(shape(v1), ideal_shape, atol=1e-6)
    x = np.array([0.0, 1.0, 0.0])
    amp = [r.trial(x, 1).marker_z_amplitude_cm for r in (intact, rigid)]
    assert amp[0] > amp[1]


def test_the_trial_through_robot_trials_is_the_fast_path_trial():
    # one trial definition: the simulated robot as a robot and a tracker behind RobotTrials
    from tensegrity.rigs import SimTrials

    for model_params in (None, default_params("v2"), SimParams()):
        source = SimTrials("intact", 11, params=model_params)
        fast = SimRobot("intact", source.sim.params, seed=11)
        for attempt, x in enumerate(([0.05, 1.0, 0.05], [0.0, 0.0, 1.0], [0.7, 0.2, 0.4])):
            assert source.run(np.array(x), attempt) == fast.trial(np.array(x), attempt).result


def test_yaw_stop_fires():
    robot = SimRobot("intact", seed=1, yaw_limit_rad=0.005)
    r = robot.trial(np.array([0.0, 1.0, 0.0]), 0)
    assert r.result.stopped_on_yaw and r.result.duration_s < 3.0
    assert np.sum(np.abs(r.yaw_rad) > 0.005) >= 4  # more than 3 strikes


def test_planar_yaw_recovers_a_rotation():
    p0 = np.random.default_rng(0).normal(size=(12, 3))
    a = 0.7
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    assert planar_yaw(p0, p0 @ R.T + [1.0, 2.0, 0.5]) == pytest.approx(a)


def test_bad_speeds_are_refused_and_nothing_is_actuated(intact):
    intact.stop()
    for bad in ([0.5, 0.5], [0.5, 1.5, 0.5], [float("nan"), 0.5, 0.5]):
        with pytest.raises(ValueError, match="speeds must be 3 values"):
            intact.set_speeds(np.array(bad))
        assert np.all(intact.data.ctrl == 0)


def test_imu_reads_gravity_at_rest_and_the_robot_stays_put(intact):
    intact._place(np.random.default_rng(0))
    intact.stop()
    intact._step(1.0)
    acc, _ = intact.imu()
    assert np.linalg.norm(acc) == pytest.approx(9.81, rel=0.05)
    start = intact.markers()
    intact._step(3.0)
    end = intact.markers()
    assert np.linalg.norm(end[:, :2].mean(0) - start[:, :2].mean(0)) < 0.005  # m, in 3 s
    assert abs(planar_yaw(start, end)) < 0.01


@pytest.mark.xfail(
    strict=True,
    reason="models v2 and v3 at rest chatter: the board's gyro reads 0.07-0.23 rad/s with the "
    "motors off, though the robot neither travels nor turns (cause not yet found)",
)
def test_the_gyro_is_quiet_at_rest(intact):
    intact._place(np.random.default_rng(0))
    intact.stop()
    intact._step(1.0)
    readings = []
    for _ in range(5):
        intact._step(0.2)
        readings.append(np.linalg.norm(intact.imu()[1]))
    assert max(readings) < 0.05


def test_learning_loop_runs_on_the_simulator(tmp_path):
    run = LearningRun.start(tmp_path / "r", RunSettings(robot="sim:intact", trials=3, seed=2))
    run.run()
    records = run.journal.records
    assert len(records) == 3 and all(r.status == "kept" for r in records)
    assert all(0 < r.duration_s <= 3.0 + 1e-9 for r in records)
    assert run.best()[1] == max(r.speed_cm_s for r in records)


def test_record_samples_imu_and_markers_at_the_firmware_rate(intact):
    rec = record(intact, np.array([0.0, 1.0, 0.0]), seconds=0.5, rate_hz=200)
    assert rec["t"].shape == (100,) and rec["accel"].shape == (100, 3)
    assert rec["markers"].shape == (100, 12, 3)
    np.testing.assert_allclose(np.diff(rec["t"]), 0.005)
    # the motors shake the board: its accelerometer reads more than gravity's steady 1 g
    assert np.std(rec["accel"], axis=0).max() > 0.5
    assert np.all(intact.data.ctrl == 0)
    with pytest.raises(ValueError, match="above the simulation rate"):
        record(intact, np.array([0.5, 0.5, 0.5]), 0.1, rate_hz=1e5)


def test_calibration_runs_exactly_its_budget_and_continues_from_its_journal(tmp_path):
    # the journal and its resume do not depend on the model: v2's candidates cost 0.6 of v3's
    # (its 1-ms step), and v3's own calibration journals replay in test_sim_v3.py
    from functools import partial

    from tensegrity.sim.calibrate import calibrate_to_file

    gaits = np.array([[0.05, 1.0, 0.05], [0.0, 0.0, 1.0]])
    calibrate = partial(calibrate_to_file, gaits=gaits, model="v2")
    seen = []
    path = tmp_path / "cal.jsonl"
    calibrate(path, 2, 1, on_score=lambda s, r: seen.append(r))
    assert seen == [False, False] and len(path.read_text().splitlines()) == 2
    seen.clear()
    best = calibrate(path, 3, 1, on_score=lambda s, r: seen.append(r))
    assert seen == [True, True, False] and len(path.read_text().splitlines()) == 3
    whole = calibrate(tmp_path / "whole.jsonl", 3, 1)
    assert best == whole
    with pytest.raises(Exception, match="scored on 1 seeds, not 2"):
        calibrate(path, 4, 2)
    with pytest.raises(Exception, match="a candidate of model v2, not v3"):
        calibrate_to_file(path, 4, 1, gaits=gaits, model="v3")
    # another search seed: another search, journaled as such, that cannot continue this one
    other = tmp_path / "other.jsonl"
    calibrate(other, 2, 1, search_seed=1)
    first = [json.loads(x.read_text().splitlines()[0]) for x in (path, other)]
    assert first[1]["search_seed"] == 1 and first[0]["params"] != first[1]["params"]
    with pytest.raises(Exception, match="not the one this search asks for"):
        calibrate(other, 3, 1)


def test_model_v2_defaults_are_a_journaled_candidate_within_the_physical_limits():
    from dataclasses import asdict

    from tensegrity.sim.calibrate import within_limits
    from tensegrity.sim.model_v2 import SimParamsV2

    journal = Path(__file__).parents[2] / "docs" / "calibration" / "model-v2.jsonl"
    lines = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
    defaults = asdict(SimParamsV2())
    close = [
        d
        for d in lines
        if all(abs(defaults[k] - v) <= 0.02 * abs(v) for k, v in d["params"].items())  # rounded
    ]
    assert len(close) == 1 and close[0]["model"] == "v2"
    assert within_limits(close[0]["figures"])


def test_validation_never_picks_a_candidate_past_a_physical_limit(tmp_path):
    from tensegrity.sim.calibrate import MAX_SAG, validate, within_limits

    journal = Path(__file__).parents[2] / "docs" / "calibration" / "model-v2.jsonl"
    good = next(
        json.loads(x)
        for x in journal.read_text().splitlines()
        if within_limits(json.loads(x)["figures"])
    )
    sagging = json.loads(json.dumps(good))
    sagging["loss"] = 0.0  # the best training loss of all, yet the robot sags
    sagging["figures"]["sag_fraction"] = MAX_SAG * 1.5
    sagging["params"]["friction"] = 0.9
    path = tmp_path / "cal.jsonl"
    path.write_text(json.dumps(sagging) + "\n" + json.dumps(good) + "\n")
    ranked = validate(path, best=2, seeds=1, gaits=np.array([[0.05, 1.0, 0.05]]))
    assert [params for _, _, params in ranked] == [good["params"]]
