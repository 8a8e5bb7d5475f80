"""Offscreen pictures of a gait: a GIF of a trial, rendered with MuJoCo (MUJOCO_GL=egl)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .model import SimParams
from .robot import SimRobot


def render_gait(
    x: np.ndarray,
    out: str | Path,
    variant: str = "intact",
    params: SimParams | None = None,
    seconds: float = 3.0,
    fps: int = 20,
    size: tuple[int, int] = (320, 240),
    seed: int = 0,
) -> Path:
    """Run gait x from the settled shape and write a GIF of it; the camera follows the robot."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    from PIL import Image

    robot = SimRobot(variant, params, seed=seed, noise=False)
    robot._place(np.random.default_rng(seed))
    robot.set_speeds(np.asarray(x, dtype=float))
    width, height = size
    renderer = mujoco.Renderer(robot.model, height, width)
    camera = mujoco.MjvCamera()
    camera.distance, camera.elevation, camera.azimuth = 0.35, -25.0, 135.0
    frames = []
    steps = max(1, round(1.0 / fps / robot.params.timestep))
    try:
        for _ in range(round(seconds * fps)):
            mujoco.mj_step(robot.model, robot.data, nstep=steps)
            camera.lookat[:] = robot.markers().mean(0)
            renderer.update_scene(robot.data, camera)
            frames.append(Image.fromarray(renderer.render()))
    finally:
        robot.stop()
        renderer.close()
    path = Path(out)
    frames[0].save(
        path, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0
    )
    return path
