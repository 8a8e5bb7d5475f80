"""Trackers: where the robot is. One interface giving the planar pose (x, y in cm, yaw in rad)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from .. import TensegrityError


class TrackingLost(TensegrityError):
    """The tracker lost the robot: the trial cannot be measured (never a distance of 0)."""


@dataclass(frozen=True)
class Pose:
    """Where the robot is on the floor at t_s. A tracker that knows its doubt says it: one
    standard deviation of the position (cm, radial) and of the yaw (rad); and a tracker that
    can lose the robot and find it again numbers its tracks, so that a trial whose start and
    stop lie on different tracks (the path between them unknown) is refused."""

    t_s: float
    x_cm: float
    y_cm: float
    yaw_rad: float
    sd_cm: float | None = None
    yaw_sd_rad: float | None = None
    track: int | None = None


class Tracker(Protocol):
    #: True if poses come while the trial runs; False if the distance comes only at the end
    live: bool

    def pose(self) -> Pose:
        """The latest pose; TrackingLost if there is none recent enough."""
        ...

    def close(self) -> None: ...


def yaw_from_quaternion(qw: float, qx: float, qy: float, qz: float) -> float:
    """Yaw (rotation about z) of a unit quaternion, in rad."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def wrap(angle: float) -> float:
    """angle to [-pi, pi]."""
    return (angle + math.pi) % (2 * math.pi) - math.pi
