"""A MuJoCo model of the six-bar tensegrity robot, its trials, calibration and pictures."""

import os

# machines without a display render offscreen through EGL; set before mujoco is first imported
os.environ.setdefault("MUJOCO_GL", "egl")
