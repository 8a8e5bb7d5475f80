"""The simulated robot's ground truth as a tracker: the strut ends' centroid and the planar
rotation (a 2-D Kabsch fit) from their positions at the trial's start, as motion capture of
the 12 strut ends would give them."""

from __future__ import annotations

from . import Pose, TrackingLost


class SimTracker:
    live = True

    def __init__(self, driver) -> None:
        self.driver = driver  # robots.sim.SimDriver

    def pose(self) -> Pose:
        from ..sim.geometry import planar_yaw

        ref = self.driver.reference
        if ref is None:
            raise TrackingLost("the simulated robot has not been placed yet")
        now = self.driver.robot.markers()
        c = now[:, :2].mean(0) * 100.0
        return Pose(self.driver.now(), float(c[0]), float(c[1]), planar_yaw(ref, now))

    def close(self) -> None:
        pass
