"""The simulated world's ground truth, over its service (tensegrity sim board --world), as a
tracker: the pose of the robot the real firmware drives in the simulator."""

from __future__ import annotations

from . import Pose


class WorldTracker:
    live = True

    def __init__(self, url: str) -> None:
        from ..sim.board import WorldClient

        self.client = WorldClient(url)

    #: pose_at(t) for a poll's own time is exact and cheap (RobotTrials asks it so)
    scheduled = True

    def pose(self) -> Pose:
        p = self.client.ask(op="pose")
        return Pose(p["t_s"], p["x_cm"], p["y_cm"], p["yaw_rad"])

    def pose_at(self, t: float) -> Pose:
        """The pose at time t of this machine's monotonic clock (the world runs on the same
        machine), or now if t is later: on a machine too busy for the physics to keep up, a
        poll that asked for "now" after a late answer asked for a later time each time, and
        a trial's wait grew without bound."""
        p = self.client.ask(op="pose", at=float(t))
        return Pose(p["t_s"], p["x_cm"], p["y_cm"], p["yaw_rad"])

    def close(self) -> None:
        self.client.close()


class WorldOperator:
    """The person between trials, in the simulator: the robot is put back in place (seeded by
    the attempt) and every trial kept."""

    def __init__(self, url: str) -> None:
        from ..sim.board import WorldClient

        self.client = WorldClient(url)
        self.attempts = 0

    def before_trial(self, trial: int, x) -> None:
        self.attempts += 1
        self.client.ask(op="place", attempt=self.attempts)

    def after_trial(self, trial: int, x, result) -> str:
        return "kept"
