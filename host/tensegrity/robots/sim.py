"""The simulated robot as a robot: set_speeds, stop, hold (which advances the physics), on the
simulator's own clock, so it runs through the same trial code (trial.RobotTrials) as the strut
board and the Qik tether. trackers/sim.py gives its ground-truth pose."""

from __future__ import annotations

import numpy as np

from . import check_speeds


class SimDriver:
    """A SimRobot driven like hardware. Its clock is the simulation's: `hold` runs the physics
    for that long (as fast as the machine can), `now` is the simulated time."""

    def __init__(self, robot) -> None:
        self.robot = robot  # a tensegrity.sim.robot.SimRobot
        self.reference: np.ndarray | None = None  # the strut ends at the trial's start
        self._target = np.zeros(3)
        self._kick_steps = 0
        self._step = 0

    def now(self) -> float:
        return float(self.robot.data.time)

    def reset_for_trial(self, attempt: int) -> None:
        """What the person does between trials: the robot back in place (seeded by attempt)."""
        self.robot.place_for(attempt)
        self.reference = self.robot.markers()

    def set_speeds(self, x: np.ndarray | list[float]) -> None:
        target, kick, kick_steps = self.robot.targets(check_speeds(x))
        self.robot.data.ctrl[:3] = target if kick is None else kick
        self._target, self._kick_steps, self._step = target, kick_steps, 0

    def hold(self, seconds: float) -> None:
        # in whole steps from the step the clock is at: data.time is a sum of steps that
        # drifts in its last bits, and seconds / timestep alone can round to a step more or
        # less than the fast path (SimRobot.trial) takes
        dt = self.robot.params.timestep
        now = self.now()
        n = max(0, round((now + seconds) / dt) - round(now / dt))
        self._step = self.robot._advance(n, self._step, self._kick_steps, self._target)

    def stop(self) -> None:
        self.robot.stop()
        self._kick_steps = 0

    def close(self) -> None:
        self.robot.stop()
