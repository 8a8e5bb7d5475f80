"""The strut board's own odometry, from its telemetry (see docs/hardware.md for its limits)."""

from __future__ import annotations

import time

from ..robots.strut import imu_reading
from . import Pose, TrackingLost


class ImuTracker:
    """Yaw (and the rough displacement) from the board's odometry.

    An MPU-6050's gyro is off by up to 20 deg/s until calibrated (its datasheet), which would
    turn a still robot by a radian in a 3-s trial: the gyro bias is measured when the tracker
    starts and again before each trial (the robot at rest after the operator's reset), and the
    odometry is zeroed at each trial's start."""

    live = True

    def __init__(self, robot, max_age_s: float = 0.3, calibrate_samples: int = 100) -> None:
        self.robot = robot  # a StrutRobot: its latest telemetry
        self.max_age_s = max_age_s
        self.calibrate_samples = calibrate_samples
        self._last_seen = None
        self._last_msg = None
        self._imu_faults = robot.imu_faults
        if calibrate_samples:
            robot.calibrate_imu(calibrate_samples)

    def before_trial(self) -> None:
        """At rest, before the gait starts: the gyro bias again, the odometry to zero."""
        if self.calibrate_samples:
            self.robot.calibrate_imu(self.calibrate_samples)
        self.robot.reset_odometry()
        self._imu_faults = self.robot.imu_faults
        self.robot.telemetry = None
        end = time.monotonic() + 0.5
        while self.robot.telemetry is None and time.monotonic() < end:
            self.robot.hold(0.02)  # the first telemetry frame from after the reset

    def pose(self) -> Pose:
        self.robot._pump()
        msg = self.robot.telemetry
        now = time.monotonic()
        if msg is not None and msg is not self._last_msg:
            self._last_msg, self._last_seen = msg, now
        if self._last_seen is None or now - self._last_seen > self.max_age_s:
            raise TrackingLost("no telemetry from the board: is telemetry_hz 0?")
        if self.robot.imu_faults != self._imu_faults:
            # the odometry went on without samples for a while: its yaw is not this trial's
            raise TrackingLost("the board's IMU failed during the trial (fault 3)")
        if not imu_reading(msg):
            raise TrackingLost("the board's IMU gives no readings (lost, or being woken again)")
        f = msg.fields()
        return Pose(now, f["odo_x"] * 100, f["odo_y"] * 100, f["yaw"])

    def close(self) -> None:
        pass
