"""The strut board's own odometry, from its telemetry (see docs/hardware.md for its limits)."""

from __future__ import annotations

import time

from . import Pose, TrackingLost


class ImuTracker:
    live = True

    def __init__(self, robot, max_age_s: float = 0.3) -> None:
        self.robot = robot  # a StrutRobot: its latest telemetry
        self.max_age_s = max_age_s
        self._last_seen = None
        self._last_msg = None

    def pose(self) -> Pose:
        self.robot._pump()
        msg = self.robot.telemetry
        now = time.monotonic()
        if msg is not None and msg is not self._last_msg:
            self._last_msg, self._last_seen = msg, now
        if self._last_seen is None or now - self._last_seen > self.max_age_s:
            raise TrackingLost("no telemetry from the board: is telemetry_hz 0?")
        f = msg.fields()
        return Pose(now, f["odo_x"] * 100, f["odo_y"] * 100, f["yaw"])

    def close(self) -> None:
        pass
