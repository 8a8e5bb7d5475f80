"""Robots: what drives the three motors. One small interface, a context that stops on exit."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

import numpy as np


class Robot(Protocol):
    def set_speeds(self, x: np.ndarray) -> None:
        """Motor speeds on the paper's scale: 0 full backward, 0.5 stopped, 1 full forward."""
        ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


def check_speeds(x: np.ndarray | list[float]) -> np.ndarray:
    """x as 3 floats in [0, 1], or a ValueError saying what was wrong."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any((arr < 0) | (arr > 1)):
        raise ValueError(f"speeds must be 3 values in [0, 1], got {np.asarray(x).tolist()}")
    return arr


@contextmanager
def stopping(robot: Robot) -> Iterator[Robot]:
    """Run a block with the robot; its motors are stopped on every way out, Ctrl-C included."""
    try:
        yield robot
    finally:
        robot.stop()
