"""A MuJoCo model of the six-bar tensegrity robot, its trials, calibration and pictures.

Physics needs no graphics: `load_mujoco()` imports MuJoCo with its OpenGL backend disabled, so
the simulator runs on a machine without any GL library; only `sim.render` needs one.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType

#: the robots the simulator builds: the paper's intact robot, one with a spring removed, and the
#: rigid replica (its springs replaced by rods)
VARIANTS = ("intact", "damaged", "rigid")

#: why MuJoCo could not be imported with the MUJOCO_GL the user set, if it could not
GL_IMPORT_ERROR: str | None = None


def load_mujoco() -> ModuleType:
    """The mujoco module, imported for physics whatever MUJOCO_GL says and whatever GL exists."""
    global GL_IMPORT_ERROR
    module = sys.modules.get("mujoco")
    if module is not None and hasattr(module, "MjModel"):
        return module
    wanted = os.environ.get("MUJOCO_GL")
    if wanted is None:
        return _import_with_gl("disable")
    try:
        return _import_with_gl(wanted)
    except Exception as e:  # a GL backend that cannot load: physics goes on without it
        GL_IMPORT_ERROR = f"{type(e).__name__}: {e}"
        for name in [n for n in sys.modules if n == "mujoco" or n.startswith("mujoco.")]:
            del sys.modules[name]
        return _import_with_gl("disable")


def _import_with_gl(value: str) -> ModuleType:
    before = os.environ.get("MUJOCO_GL")
    os.environ["MUJOCO_GL"] = value
    try:
        import mujoco
    finally:
        if before is None:
            del os.environ["MUJOCO_GL"]
        else:
            os.environ["MUJOCO_GL"] = before
    return mujoco
