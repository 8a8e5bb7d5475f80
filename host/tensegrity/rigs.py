"""A rig: what runs the trials, opened from a robot spec in one place.

The commands name a robot (`sim:intact`, `function:corners`, `rig.toml`); this module opens
it: for a TOML file the robot (the strut board or the Qik tether), its tracker (motion capture,
the board's IMU, a person with a ruler, the simulator's ground truth) and its operator; for the
simulator its robot and ground truth driven like hardware; for a test function the function.
The trial runner (trial.py) then uses what was opened; the robots and trackers know nothing
of trials or specs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .config import ConfigError, load
from .robots import parse_robot_spec, sim_variant
from .trial import FunctionTrials, RobotTrials, TrialSource

__all__ = [
    "CameraSimTrials",
    "SimTrials",
    "open_operator",
    "open_robot",
    "open_robot_config",
    "open_tracker",
    "open_trials",
]


def open_trials(spec: str, seed: int, model: str | None = None) -> TrialSource:
    """A trial source from a robot spec: sim[:intact|damaged|rigid][@MODEL], function:NAME,
    FILE.toml. `model` is the simulator model when the spec names none (default: the current
    default model)."""
    kind, arg = parse_robot_spec(spec)
    if kind == "toml":
        return open_robot_config(arg)
    if kind == "function":
        return FunctionTrials(arg)
    variant, named = sim_variant(arg)
    return SimTrials(variant, seed, model=named or model)


class SimTrials(RobotTrials):
    """The simulator as a trial source: the simulated robot (robots.sim.SimDriver) and its
    ground truth (trackers.sim.SimTracker) through the same trial code as the hardware."""

    def __init__(
        self,
        variant: str,
        seed: int,
        params=None,
        yaw_rule: str = "strikes",
        model: str | None = None,
    ) -> None:
        from .robots.sim import SimDriver
        from .sim.models import DEFAULT_MODEL, default_params
        from .sim.robot import SimRobot
        from .trackers.sim import SimTracker

        if params is None:
            params = default_params(model or DEFAULT_MODEL)
        self.sim = SimRobot(variant, params, seed, yaw_rule)
        driver = SimDriver(self.sim)
        super().__init__(driver, SimTracker(driver), f"sim:{variant}", yaw_rule)

    def describe(self) -> dict[str, object]:
        """What the results depend on, for run.json: the model, the variant, every parameter."""
        return {
            "model": getattr(self.sim.params, "model", "v1"),
            "variant": self.sim.variant,
            "params": self.sim.params.to_dict(),
        }


class CameraSimTrials(RobotTrials):
    """The simulated robot measured by the simulated webcam (sim/camera.py) through the camera
    tracker, as a user's rig would be: the tracker uses the calibration it makes itself from
    rendered views of the board, and the cards as measured on the robot, not the simulator's
    truth. `truth` is the simulator's ground truth beside it."""

    def __init__(
        self,
        variant: str,
        seed: int,
        params=None,
        spec=None,
        yaw_rule="strikes",
        model: str | None = None,
        calibration=None,
        views: int = 24,
        floor_rgb: tuple[float, float, float] | None = None,
    ) -> None:
        from .robots.sim import SimDriver  # noqa: F401 (the driver below is one)
        from .sim.camera import SimCamera, SimCameraDriver, WebcamSpec
        from .sim.models import DEFAULT_MODEL, default_params
        from .sim.robot import SimRobot
        from .sim.scene import Scene, measured_markers
        from .trackers.camera import CameraTracker
        from .trackers.sim import SimTracker
        from .vision.calibration import calibrate
        from .vision.locate import Locator
        from .vision.markers import FloorMarkers

        if params is None:
            params = default_params(model or DEFAULT_MODEL)
        self.sim = SimRobot(variant, params, seed, yaw_rule)
        self.markers = measured_markers(self.sim)
        self.spec = spec or WebcamSpec(seed=seed)
        scene = Scene(robot_markers=self.markers)
        if floor_rgb is not None:  # a light or a wooden floor in place of the dark mat
            scene = Scene(robot_markers=self.markers, floor_rgb=floor_rgb)
        self.camera = SimCamera(self.sim, self.spec, scene)
        if calibration is None:
            calibration = calibrate(self.camera.board_views(views, seed=seed))
        self.calibration = calibration
        driver = SimCameraDriver(self.sim, self.camera)
        tracker = CameraTracker(
            Locator(calibration, self.markers, FloorMarkers()),
            clock=driver.now,
            advance=driver.hold,
            period_s=1 / self.spec.fps,
        )
        driver.sink = tracker.feed
        self.driver = driver
        self.truth = SimTracker(driver)
        super().__init__(driver, tracker, f"sim:{variant}+camera", yaw_rule)

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.camera.close()


def open_robot(robot: dict[str, Any], path: str | Path = "the robot config"):
    """The robot of a checked [robot] table (see load)."""
    if robot["kind"] == "qik":
        from .robots.qik import QikConfig, QikMotor, QikRobot

        kw = {k: v for k, v in robot.items() if k not in ("kind", "motors")}
        if "motors" in robot:
            kw["motors"] = tuple(QikMotor(**m) for m in robot["motors"])
        try:
            config = QikConfig(**kw)
        except ValueError as e:  # what only the whole table can say (a motor used twice)
            raise ConfigError(f"{path}: [robot] {e}") from e
        return QikRobot(config)
    from .robots.strut import StrutRobot

    return StrutRobot(
        robot["port"],
        baudrate=robot.get("baud", 115200),
        ttl_ms=robot.get("ttl_ms", 0),
        ack_timeout_s=float(robot.get("ack_timeout_s", 0.1)),
        retries=robot.get("retries", 3),
    )


def camera_setup(tracker: dict[str, Any], path: str | Path = "the robot config"):
    """The calibration, the robot's cards and the floor markers of a [tracker] kind "camera"
    table (VisionError naming what is wrong)."""
    from .vision import calibration
    from .vision.markers import FloorMarkers, RobotMarkers

    calib_path = Path(tracker["calibration"])
    if not calib_path.is_absolute():
        calib_path = Path(path).parent / calib_path
    calib = calibration.load(calib_path)
    robot_kw = {
        k: float(tracker[k]) for k in ("pair_gap_mm", "marker_mm", "lift_mm") if k in tracker
    }
    markers = RobotMarkers(**robot_kw)
    floor_kw: dict[str, Any] = {}
    if "floor" in tracker:
        floor_kw["places"] = {
            int(k): (float(v[0]), float(v[1])) for k, v in tracker["floor"].items()
        }
    if "floor_marker_mm" in tracker:
        floor_kw["marker_mm"] = float(tracker["floor_marker_mm"])
    floor = FloorMarkers(**floor_kw)
    from .vision.markers import check_ids

    check_ids(markers, floor)
    return calib, markers, floor


def open_camera_tracker(tracker: dict[str, Any], path: str | Path = "the robot config"):
    from .trackers.camera import CameraTracker
    from .vision.locate import Locator
    from .vision.sources import open_source

    calib, markers, floor = camera_setup(tracker, path)
    source = open_source(
        tracker["device"],
        tracker.get("width", calib.size[0]),
        tracker.get("height", calib.size[1]),
        tracker.get("fps", 30),
        tracker.get("latency_s", 0.03),
    )
    return CameraTracker(
        Locator(calib, markers, floor),
        source,
        max_age_s=tracker.get("max_age_s", 0.5),
        period_s=1 / tracker.get("fps", 30),
    )


def open_tracker(tracker: dict[str, Any], robot):
    kind = tracker["kind"]
    if kind == "manual":
        from .trackers.manual import ManualTracker

        return ManualTracker()
    if kind == "world":
        from .trackers.world import WorldTracker

        return WorldTracker(tracker["url"])
    if kind == "imu":
        from .trackers.imu import ImuTracker

        return ImuTracker(
            robot, tracker.get("max_age_s", 0.3), tracker.get("calibrate_samples", 100)
        )
    if kind == "camera":
        return open_camera_tracker(tracker)
    from .trackers.mocap import MocapTracker, connect

    return MocapTracker(
        connect(tracker["system"], tracker["hostname"], tracker.get("options", {})),
        tracker["rigid_body"],
        tracker.get("max_age_s", 0.2),
    )


def open_operator(path: str | Path):
    """The config's operator, or None for the console's (the default)."""
    operator = load(path)["operator"]
    if operator["kind"] == "world":
        from .trackers.world import WorldOperator

        return WorldOperator(operator["url"])
    return None


def open_robot_config(path: str | Path):
    cfg = load(path)
    robot = open_robot(cfg["robot"], path)
    try:
        if cfg["tracker"]["kind"] == "camera":
            tracker = open_camera_tracker(cfg["tracker"], path)
        else:
            tracker = open_tracker(cfg["tracker"], robot)
    except BaseException:
        robot.close()
        raise
    trial = cfg["trial"]
    return RobotTrials(
        robot,
        tracker,
        name=str(path),
        yaw_rule=trial.get("yaw_rule", "strikes"),
        trial_s=trial.get("trial_s", 3.0),
    )
