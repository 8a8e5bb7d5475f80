"""`tensegrity camera check` decides: each verdict on frames the simulated webcam renders of
setups that pass and setups that would measure trials wrong (vision/checks.py)."""

import math
import os
from dataclasses import replace

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def watched(seconds=1.2, **kw):
    """The tracker's view of the robot at rest for `seconds` in a simulated setup (the true
    calibration: these are checks of the setup, not of calibrating)."""
    from tensegrity.rigs import CameraSimTrials
    from tensegrity.sim.camera import WebcamSpec
    from tensegrity.vision.checks import assess

    spec = WebcamSpec(seed=1).with_(**kw.pop("spec", {}))
    calib = replace(spec.calibration(), rms_px=kw.pop("rms_px", 0.2))
    variant = kw.pop("variant", "intact")
    rig = CameraSimTrials(variant, 1, spec=spec, calibration=calib, **kw)
    try:
        rig.driver.reset_for_trial(0)
        rig.driver.hold(seconds)
        poses = rig.tracker.recent_poses(seconds)
        verdicts = {v.name: v for v in assess(rig.tracker, poses, calib)}
    finally:
        rig.close()
    return verdicts, poses


@pytest.fixture(scope="module")
def default():
    return watched()


@pytest.mark.render
def test_the_default_setup_passes_every_check(default):
    verdicts, _ = default
    assert {
        "calibration",
        "frame rate",
        "floor",
        "robot at rest",
        "cards",
        "feet",
        "floor under the robot",
        "jitter at rest",
    } <= set(verdicts)
    assert all(v.ok for v in verdicts.values()), [v.line() for v in verdicts.values()]
    assert verdicts["cards"].figure.startswith("the cards are 2")  # about 20 px at 55 cm, 1280x720


@pytest.mark.render
def test_a_light_floor_fails_with_what_to_change():
    verdicts, _ = watched(floor_rgb=(0.82, 0.80, 0.74))
    v = verdicts["floor under the robot"]
    assert not v.ok and "dark matte mat" in v.line()


@pytest.mark.render
@pytest.mark.parametrize(
    "spec, advice",
    [
        ({"width": 640, "height": 480}, "use 1280x720"),
        ({"height_m": 1.3}, "move the camera closer"),
    ],
)
def test_cards_too_small_to_read_fail_with_what_to_change(spec, advice):
    verdicts, _ = watched(spec=spec)
    v = verdicts["cards"]
    assert not v.ok and advice in v.line(), v.line()


@pytest.mark.render
def test_a_damaged_robot_whose_cards_do_not_fit_its_shape_is_said_so():
    verdicts, _ = watched(variant="damaged")
    v = verdicts["robot at rest"]
    assert not v.ok and "do not fit the robot's shape" in v.line(), v.line()
    assert "is a spring off" in v.line()


@pytest.mark.render
def test_a_slow_camera_fails_with_what_to_change(default):
    verdicts, _ = watched(seconds=2.0, spec={"fps": 5.0, "exposure_s": 0.016})
    v = verdicts["frame rate"]
    assert not v.ok and v.figure.startswith("5.0 frames/s") and "30 frames/s" in v.line()
    assert default[0]["frame rate"].ok and default[0]["frame rate"].figure.startswith("30.0")


@pytest.mark.render
def test_a_poor_calibration_fails(default):
    verdicts, _ = watched(seconds=0.8, rms_px=1.6)
    v = verdicts["calibration"]
    assert not v.ok and "1.60 px" in v.figure and "calibrate again" in v.line()
    assert default[0]["calibration"].ok


def test_a_robot_that_jitters_at_rest_fails(default):
    from tensegrity.vision.checks import MAX_JITTER_MM, assess

    class Seen:  # what a tracker saw: its stats, and nothing more (the other checks say so)
        def __init__(self):
            self.locator = type("L", (), {"floor": None, "_last_robot": None})()
            self.locator.floor_markers = type("F", (), {"places": {20: (0, 0)}})()
            self.locator.robot = type("R", (), {"ids": tuple(range(12))})()
            self.last_detections, self.last_frame = {}, None

        def stats(self):
            return {"located_share": 1.0, "floor_frames": 60}

    _, poses = default
    rng = np.random.default_rng(0)
    shaky = [
        (t, replace(f, centre=f.centre + np.r_[rng.normal(0, 0.003, 2), 0.0])) for t, f in poses
    ]
    calib = type("C", (), {"rms_px": 0.2})()
    verdicts = {v.name: v for v in assess(Seen(), shaky, calib)}
    assert not verdicts["jitter at rest"].ok and not verdicts["floor"].ok
    assert not verdicts["cards"].ok  # no card read
    steady = {v.name: v for v in assess(Seen(), poses, calib)}
    assert steady["jitter at rest"].ok
    assert float(steady["jitter at rest"].figure.split(" mm")[0]) < MAX_JITTER_MM
    assert math.isfinite(float(verdicts["jitter at rest"].figure.split(" mm")[0]))
