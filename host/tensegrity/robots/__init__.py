"""Robots: what drives the three motors. One small interface, a context that stops on exit, and
the robot specs the commands take (`sim:intact`, `function:corners`, `rig.toml`)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    import numpy as np

from ..sim import VARIANTS as SIM_VARIANTS

DEFAULT_ROBOT = "sim:intact"
FUNCTIONS = ("corners", "hartmann3", "branin", "ackley3", "rosenbrock3", "levy3", "far")
ROBOTS = (
    *(f"sim:{v}" for v in SIM_VARIANTS),
    *(f"function:{f}" for f in FUNCTIONS),
    "ROBOT.toml",
)


class Robot(Protocol):
    def set_speeds(self, x: np.ndarray) -> None:
        """Motor speeds on the paper's scale: 0 full backward, 0.5 stopped, 1 full forward."""
        ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


def check_speeds(x: np.ndarray | list[float]) -> np.ndarray:
    """x as 3 floats in [0, 1], or a ValueError saying what was wrong."""
    import numpy as np

    arr = np.asarray(x, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any((arr < 0) | (arr > 1)):
        raise ValueError(f"speeds must be 3 values in [0, 1], got {np.asarray(x).tolist()}")
    return arr


def parse_robot_spec(spec: str) -> tuple[str, str]:
    """(kind, argument) of a robot spec: ("sim", variant), ("function", name) or ("toml", path).

    ValueError naming what is allowed for anything else; nothing is opened.
    """
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"a robot spec is needed; allowed: {', '.join(ROBOTS)}")
    if spec.endswith(".toml"):
        return "toml", spec
    kind, colon, arg = spec.partition(":")
    if kind == "sim":
        variant, _, model = (arg or "intact").partition("@")
        if variant not in SIM_VARIANTS:
            raise ValueError(
                f"unknown simulated robot {spec!r}; allowed: "
                + ", ".join(f"sim:{v}" for v in SIM_VARIANTS)
                + " (with @MODEL for a model other than the default: sim:intact@v1)"
            )
        from ..sim.models import MODELS

        if model and model not in MODELS:
            raise ValueError(
                f"unknown simulator model {model!r} in {spec!r}; models: " + ", ".join(MODELS)
            )
        return "sim", variant + (f"@{model}" if model else "")
    if kind == "function":
        if arg not in FUNCTIONS:
            what = "needs a name" if not arg else f"has no test function {arg!r}"
            raise ValueError(
                f"robot {spec!r} {what}; allowed: " + ", ".join(f"function:{f}" for f in FUNCTIONS)
            )
        return "function", arg
    raise ValueError(f"unknown robot {spec!r}; allowed: {', '.join(ROBOTS)}")


def sim_variant(arg: str) -> tuple[str, str | None]:
    """(variant, model or None) of a parsed sim spec's argument ("intact@v1")."""
    variant, _, model = arg.partition("@")
    return variant, model or None


def is_hardware(spec: str) -> bool:
    """True for a robot with real motors (a TOML config), False for the simulator and functions."""
    return isinstance(spec, str) and spec.endswith(".toml")


@contextmanager
def stopping(robot: Robot) -> Iterator[Robot]:
    """Run a block with the robot; its motors are stopped on every way out, Ctrl-C included."""
    try:
        yield robot
    finally:
        robot.stop()
