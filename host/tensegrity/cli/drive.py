"""tensegrity drive: one gait, one trial, on any robot."""

from __future__ import annotations

import argparse

from ..robots import DEFAULT_ROBOT, ROBOTS
from .args import add_gait, check_config, robot_spec, seconds_at_most, seed_number
from .output import num
from .signals import import_numerics


def add_parser(sub) -> None:
    drive = sub.add_parser(
        "drive",
        help="run one gait for one trial and print its result",
        description="Run one gait for one trial and print the distance covered, the time it "
        "ran and the speed: distance over the whole trial length (3 s), in cm/s, as the "
        "paper scores it, also when the trial stopped early on yaw.",
    )
    drive.add_argument(
        "--robot",
        type=robot_spec,
        default=DEFAULT_ROBOT,
        help=f"what runs the trial (default {DEFAULT_ROBOT}; {', '.join(ROBOTS)})",
    )
    add_gait(drive)
    drive.add_argument(
        "--seconds",
        type=seconds_at_most("--seconds", 60.0),
        default=3.0,
        help="trial length in seconds (default 3, at most 60)",
    )
    drive.add_argument(
        "--seed",
        type=seed_number,
        default=0,
        help="on a simulated robot, the seed of its placement and noise (default 0)",
    )
    drive.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    check_config(args.robot)
    import_numerics(args.robot)
    import numpy as np

    x = np.array([args.v1, args.v2, args.v3])
    from ..rigs import open_trials
    from ..trial import RobotTrials

    source = open_trials(args.robot, args.seed)  # the same trial code for every robot
    if isinstance(source, RobotTrials):
        source.trial_s = args.seconds
        if hasattr(source.robot, "ttl_ms"):  # the board's own stop: the trial, and a margin
            source.robot.ttl_ms = min(60000, int(args.seconds * 1000) + 1000)
    try:
        result = source.run(x, 0)
    finally:
        source.close()
    turned = ", stopped on yaw" if result.stopped_on_yaw else ""
    print(
        f"gait {' '.join(num(v, 3) for v in x)}: {num(result.distance_cm, 2)} cm in "
        f"{num(result.duration_s, 2)} s{turned}; speed {num(result.speed_cm_s, 2)} cm/s "
        f"(distance / {args.seconds:g} s)"
    )
    return 0
