"""One trial: run a gait for 3 s, watch the yaw, measure the distance covered.

The paper's performance is the distance from start to end divided by 3 s, in cm/s; if the yaw
exceeds 1 rad the trial stops and the distance up to that point counts. The authors' code samples
the yaw at 10 Hz and stops after more than 3 consecutive "strikes" over the limit, a strike count
that decays by one on each sample under the limit (`StrikeRule`); `PlainYawRule` stops at the first
sample over the limit, as the paper's text reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from . import TensegrityError
from .learn.functions import get_function
from .robots import DEFAULT_ROBOT, ROBOTS

__all__ = [
    "DEFAULT_ROBOT",
    "ROBOTS",
    "FunctionTrials",
    "PlainYawRule",
    "RobotTrials",
    "StrikeRule",
    "TrialError",
    "TrialResult",
    "TrialSource",
    "make_yaw_rule",
    "result_from_positions",
]

TRIAL_S = 3.0
YAW_LIMIT_RAD = 1.0
YAW_RATE_HZ = 10.0


class TrialError(TensegrityError):
    """A trial could not be measured (robot fault, tracking lost): it is not data."""


@dataclass(frozen=True)
class TrialResult:
    speed_cm_s: float
    distance_cm: float
    duration_s: float
    stopped_on_yaw: bool
    #: one standard deviation of the distance, where the tracker says its doubt (the camera)
    distance_sd_cm: float | None = None
    #: the turn from start to stop (rad), where the tracker measures the yaw
    turn_rad: float | None = None

    def __post_init__(self) -> None:
        for key in ("speed_cm_s", "distance_cm", "duration_s"):
            value = getattr(self, key)
            if not math.isfinite(value) or value < 0:
                raise TrialError(f"{key} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class FunctionValue(TrialResult):
    """A test function's value in a speed's place. Not clipped at 0: most test functions
    (Branin, Levy, Ackley, Rosenbrock, far) are negative over much of the cube or all of it,
    and a benchmark must learn from the function itself."""

    def __post_init__(self) -> None:
        for key in ("speed_cm_s", "distance_cm", "duration_s"):
            if not math.isfinite(getattr(self, key)):
                raise TrialError(f"{key} must be finite, got {getattr(self, key)!r}")


class StrikeRule:
    """The authors' yaw rule: stop after more than `max_strikes` net samples over the limit."""

    def __init__(self, limit_rad: float = YAW_LIMIT_RAD, max_strikes: int = 3) -> None:
        if not limit_rad > 0:
            raise ValueError(f"limit_rad must be > 0, got {limit_rad!r}")
        if max_strikes < 0:
            raise ValueError(f"max_strikes must be >= 0, got {max_strikes!r}")
        self.limit_rad = limit_rad
        self.max_strikes = max_strikes
        self.strikes = 0

    def reset(self) -> None:
        self.strikes = 0

    def update(self, yaw_rad: float) -> bool:
        """Feed one yaw sample (relative to the start); True: stop the trial now."""
        if abs(yaw_rad) > self.limit_rad:
            self.strikes += 1
        else:
            self.strikes = max(self.strikes - 1, 0)
        return self.strikes > self.max_strikes


class PlainYawRule:
    """Stop at the first yaw sample over the limit."""

    def __init__(self, limit_rad: float = YAW_LIMIT_RAD) -> None:
        if not limit_rad > 0:
            raise ValueError(f"limit_rad must be > 0, got {limit_rad!r}")
        self.limit_rad = limit_rad

    def reset(self) -> None:
        pass

    def update(self, yaw_rad: float) -> bool:
        return abs(yaw_rad) > self.limit_rad


def result_from_positions(
    start_cm: np.ndarray,
    end_cm: np.ndarray,
    stopped_on_yaw: bool,
    elapsed_s: float,
    trial_s: float = TRIAL_S,
    sd_cm: float | None = None,
    turn_rad: float | None = None,
) -> TrialResult:
    """The paper's measure: straight-line distance start to end over the full trial time."""
    distance = float(
        np.linalg.norm(np.asarray(end_cm, float)[:2] - np.asarray(start_cm, float)[:2])
    )
    return TrialResult(distance / trial_s, distance, elapsed_s, stopped_on_yaw, sd_cm, turn_rad)


#: a trial whose distance is less certain than this (one sd, cm) is refused, not kept: the
#: camera's error budget is 5 mm
MAX_DISTANCE_SD_CM = 0.3
#: and one whose yaw along the way is less certain than this (rad): the yaw rule's decisions
#: are made on it
MAX_YAW_SD_RAD = 0.12


def check_track(start, now) -> None:
    """TrackingLost if the robot was lost and found afresh since the start (the path between,
    and its yaw, unknown), for a tracker that numbers its tracks."""
    from .trackers import TrackingLost

    if start.track is not None and now.track != start.track:
        raise TrackingLost(
            f"the robot was lost and found afresh during the trial (track {start.track} to "
            f"{now.track}): the path between, and its yaw, are not known"
        )


def check_measured(start, end) -> float | None:
    """The distance's sd from two poses that carry their doubt (None if they do not);
    TrackingLost if the robot was found afresh between them (the path between unknown) or the
    distance or yaw is less certain than a trial may be."""
    from .trackers import TrackingLost

    check_track(start, end)
    if start.sd_cm is None or end.sd_cm is None:
        return None
    sd = math.hypot(start.sd_cm, end.sd_cm)
    if sd > MAX_DISTANCE_SD_CM:
        raise TrackingLost(
            f"the distance is uncertain by {sd * 10:.1f} mm (one sd; at most "
            f"{MAX_DISTANCE_SD_CM * 10:g} is kept)"
        )
    yaw_sd = max(start.yaw_sd_rad or 0.0, end.yaw_sd_rad or 0.0)
    if yaw_sd > MAX_YAW_SD_RAD:
        raise TrackingLost(
            f"the yaw is uncertain by {yaw_sd:.3f} rad (one sd; at most {MAX_YAW_SD_RAD:g})"
        )
    return sd


class TrialSource(Protocol):
    """Something that runs a gait and says how it went: a robot with its tracker, a function."""

    name: str

    def run(self, x: np.ndarray, attempt: int) -> TrialResult: ...

    def close(self) -> None: ...


class FunctionTrials:
    """A built-in test function standing in for the robot: its value is the speed in cm/s."""

    def __init__(self, function: str) -> None:
        self.function = get_function(function)
        self.name = f"function:{function}"

    def run(self, x: np.ndarray, attempt: int) -> TrialResult:
        value = float(self.function.fn(np.asarray(x, dtype=float))[0])
        return FunctionValue(value, value * TRIAL_S, TRIAL_S, False)

    def close(self) -> None:
        pass


def stop_on_the_way_out(robot, error: BaseException) -> None:
    """Stop the motors after `error`; if that fails too (a board that died), the first error
    is the one to tell, with the failed stop noted on it, not hidden behind it."""
    try:
        robot.stop()
    except Exception as e:  # noqa: BLE001 - any failure here is secondary to `error`
        error.add_note(f"stopping the motors afterwards failed too: {e}")


def make_yaw_rule(name: str, limit_rad: float = YAW_LIMIT_RAD) -> StrikeRule | PlainYawRule:
    """A fresh yaw rule by name: "strikes" (the authors' code) or "plain" (the paper's text)."""
    if name == "strikes":
        return StrikeRule(limit_rad)
    if name == "plain":
        return PlainYawRule(limit_rad)
    raise ValueError(f"yaw_rule must be 'strikes' or 'plain', got {name!r}")


class RobotTrials:
    """A real robot and a tracker: the paper's trial, timed by the clock.

    The yaw is sampled at 10 Hz and fed to the yaw rule; the motors stop on every way out. A
    tracker that loses the robot makes the trial fail (TrialError), never a distance of 0.
    """

    def __init__(
        self,
        robot,
        tracker,
        name: str,
        yaw_rule: str = "strikes",
        trial_s: float = TRIAL_S,
        limit_rad: float = YAW_LIMIT_RAD,
    ) -> None:
        make_yaw_rule(yaw_rule, limit_rad)  # checks the name now, not at the first trial
        #: where a tracker that records (the camera) saves each trial's video, or None
        self.record_dir = None
        self.robot = robot
        self.tracker = tracker
        self.name = name
        self.yaw_rule = yaw_rule
        self.trial_s = trial_s
        self.limit_rad = limit_rad

    def _now(self) -> float:
        """The robot's clock: a simulated robot's own time, else the wall clock."""
        import time

        now = getattr(self.robot, "now", None)
        return now() if now is not None else time.monotonic()

    def _wait_until(self, t: float) -> None:
        import time

        remaining = t - self._now()
        if remaining > 0:
            hold = getattr(self.robot, "hold", None)
            if hold is not None:
                hold(remaining)  # keeps the link alive meanwhile (or runs the simulation)
            else:
                time.sleep(remaining)

    def run(self, x: np.ndarray, attempt: int) -> TrialResult:
        from .trackers import TrackingLost, wrap

        rule = make_yaw_rule(self.yaw_rule, self.limit_rad)
        reset = getattr(self.robot, "reset_for_trial", None)
        if reset is not None:
            reset(attempt)  # a simulated robot is put back in place as the person would
        live = self.tracker.live
        read_errors = getattr(self.robot, "errors", None)
        if read_errors is not None:
            read_errors()  # reading clears it: the serial timeout fired while the operator reset
        prepare = getattr(self.tracker, "before_trial", None)
        # a tracker that keeps its poses in time (the camera) gives them at the gait's start
        # and stop, between the frames either side; others give their latest
        pose_at = getattr(self.tracker, "pose_at", None)
        recording = self.record_dir is not None and hasattr(self.tracker, "start_recording")
        try:
            if prepare is not None:
                prepare()
            if recording:
                from pathlib import Path

                Path(self.record_dir).mkdir(parents=True, exist_ok=True)
                self.tracker.start_recording(Path(self.record_dir) / f"trial-{attempt:04d}.avi")
            t0 = self._now()
            start = (pose_at(t0) if pose_at is not None else self.tracker.pose()) if live else None
            last = start
            stopped = False
            try:
                self.robot.set_speeds(x)
                # a tracker that can say where the robot was at a given time (the simulated
                # world) is asked for each poll's own time: one late answer then does not make
                # the next poll ask for a later time, and the next later still
                scheduled = pose_at is not None and getattr(self.tracker, "scheduled", False)
                for k in range(round(self.trial_s * YAW_RATE_HZ)):
                    self._wait_until(t0 + (k + 1) / YAW_RATE_HZ)
                    if live:
                        if scheduled:
                            last = pose_at(t0 + (k + 1) / YAW_RATE_HZ)
                        else:
                            last = self.tracker.pose()
                        check_track(start, last)  # the same track, or no yaw to judge by
                        if rule.update(wrap(last.yaw_rad - start.yaw_rad)):
                            stopped = True
                            break
                t_stop = self._now()
            except BaseException as e:
                stop_on_the_way_out(self.robot, e)
                raise
            self.robot.stop()
            elapsed = min(self._now() - t0, self.trial_s)
            sd_cm = None
            if live:
                if pose_at is not None:
                    last = pose_at(t_stop)
                confirm = getattr(self.tracker, "confirm", None)
                if confirm is not None:  # watch it at rest a moment, to confirm its track
                    self._wait_until(t_stop + self.tracker.confirm_s)
                    confirm(t_stop, last)
                refine = getattr(self.tracker, "refine", None)
                if refine is not None:  # the start's yaw from the robot at rest before the gait
                    start, last = refine(t0, start, t_stop, last)
                sd_cm = check_measured(start, last)
            if read_errors is not None:  # the Qik's error byte, after every trial
                errors = {d: e for d, e in read_errors().items() if e}
                if errors:
                    raise TrialError(f"motor controller errors during the trial: {errors}")
            if live:
                return result_from_positions(
                    np.array([start.x_cm, start.y_cm]),
                    np.array([last.x_cm, last.y_cm]),
                    stopped,
                    elapsed,
                    self.trial_s,
                    sd_cm,
                    wrap(last.yaw_rad - start.yaw_rad),
                )
            distance, stopped = self.tracker.final()
        except TrackingLost as e:
            raise TrialError(f"tracking lost: {e}") from e
        finally:
            if recording:
                self.tracker.stop_recording()
        return TrialResult(distance / self.trial_s, distance, elapsed, stopped)

    def close(self) -> None:
        try:
            self.robot.close()
        finally:
            self.tracker.close()
