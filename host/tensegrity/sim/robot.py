"""The simulated robot: MuJoCo stepping, the fast 3-s trial, IMU readings and strut-end
markers. Driven like hardware (robots.sim, trackers.sim), it is opened by rigs.open_trials."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .. import TensegrityError
from ..robots import check_speeds
from ..trackers import wrap
from ..trial import (
    TRIAL_S,
    YAW_RATE_HZ,
    TrialResult,
    make_yaw_rule,
    result_from_positions,
)
from .geometry import planar_yaw
from .model import SimParams, build_mjcf

__all__ = ["SimRobot", "SimTrialResult", "loaded_poses", "model_xml", "planar_yaw", "record"]


def model_xml(params, variant: str) -> str:
    """The MJCF of a variant in the parameters' model (v1; v2 and the models built on it)."""
    if getattr(params, "model", "v1") == "v1":
        return build_mjcf(params, variant)
    from .model_v2 import build_mjcf_v2

    poses = loaded_poses(params) if variant == "rigid" else None
    return build_mjcf_v2(params, variant, poses)


_POSES: dict[object, np.ndarray] = {}


def loaded_poses(params) -> np.ndarray:
    """The soft robot's six strut poses (position, quaternion) once settled under its weight,
    centred on the origin: the shape its rigid replica is built in."""
    if params in _POSES:
        return _POSES[params]
    from . import load_mujoco
    from .model_v2 import build_mjcf_v2

    mj = load_mujoco()
    m = mj.MjModel.from_xml_string(build_mjcf_v2(params, "intact"))
    d = mj.MjData(m)
    mj.mj_step(m, d, nstep=max(1, round(SETTLE_S / params.timestep)))
    ids = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, f"strut{k}") for k in range(6)]
    pos = d.xpos[ids].copy()
    pos[:, :2] -= pos[:, :2].mean(0)
    poses = np.hstack([pos, d.xquat[ids]])
    _POSES[params] = poses
    return poses


SETTLE_S = 1.5
RESETTLE_S = 0.3
#: the frame rate the markers' heights are read at during a trial: the paper's motion capture,
#: OptiTrack Prime 13 cameras, captures at up to 240 frames/s (NaturalPoint's specification; the
#: paper does not give the rate it used). Read at the yaw check's 10 Hz instead, the amplitude
#: misses most of the peaks: a fifth of it for the soft robot and a third for the replica.
MOCAP_RATE_HZ = 240.0


def _quat_mul(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    w0, x0, y0, z0 = q
    w1, x1, y1, z1 = r
    return np.array(
        [
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
        ]
    )


class SimDiverged(TensegrityError):
    """The simulation became unstable (MuJoCo reset it): the parameters need a smaller step."""


log = logging.getLogger(__name__)
#: MuJoCo's last warning, as its handler below received it
_last_warning: str | None = None


def _mujoco_warning(message: str) -> None:
    global _last_warning
    _last_warning = message
    log.warning("MuJoCo: %s", message)


def _route_warnings(mujoco) -> None:
    """MuJoCo's warnings (an unstable simulation reset, a buffer full) go to Python's logging.
    Without a handler MuJoCo appends them to MUJOCO_LOG.TXT in whatever the working directory
    is; a handler the importing program has set is left as it is."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


@dataclass(frozen=True)
class SimTrialResult:
    result: TrialResult
    yaw_rad: np.ndarray  # yaw at each 10-Hz sample
    #: the paper's "maximum amplitude of the markers": of the 4 strut ends highest at the start
    #: (where markers sit on the robot), the largest (max - min) height during the trial, read
    #: at the motion capture's frame rate (MOCAP_RATE_HZ)
    marker_z_amplitude_cm: float


class SimRobot:
    """One variant of the robot in MuJoCo. Trials are seeded by (seed, attempt)."""

    def __init__(
        self,
        variant: str = "intact",
        params: SimParams | None = None,
        seed: int = 0,
        yaw_rule: str = "strikes",
        noise: bool = True,
        yaw_limit_rad: float = 1.0,
    ) -> None:
        from . import load_mujoco

        mujoco = load_mujoco()
        _route_warnings(mujoco)

        self._mj = mujoco
        self.variant = variant
        if params is None:
            from .models import DEFAULT_MODEL, default_params

            params = default_params(DEFAULT_MODEL)
        self.params = params
        self.seed = int(seed)
        self.noise = noise
        make_yaw_rule(yaw_rule, yaw_limit_rad)  # checks the name now, not at the first trial
        self.yaw_rule = yaw_rule
        self.yaw_limit_rad = yaw_limit_rad
        self.model = mujoco.MjModel.from_xml_string(model_xml(self.params, variant))
        self.data = mujoco.MjData(self.model)
        self._v2 = getattr(self.params, "model", "v1") != "v1"  # v2 and v3's DC motors
        self._sites = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"end{i}") for i in range(12)]
        )
        # the command of each motor at full speed: a speed (v1's servo) or the drive (v2, v3)
        self._omega = self.model.actuator_ctrlrange[:3, 1].copy()
        self._friction0 = self.model.geom_friction.copy()
        self._free_joints = [
            j
            for j in range(self.model.njnt)
            if self.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
        ]
        self._steps_per_sample = max(1, round(1.0 / YAW_RATE_HZ / self.params.timestep))
        # where in each yaw sample's steps the markers are read as the motion capture would
        frames = max(1, min(self._steps_per_sample, round(MOCAP_RATE_HZ / YAW_RATE_HZ)))
        self._frame_ends = [
            round(k * self._steps_per_sample / frames) for k in range(1, frames + 1)
        ]
        mujoco.mj_resetData(self.model, self.data)
        self._step(SETTLE_S)
        self._check_stable("settling")
        self._settled_qpos = self.data.qpos.copy()

    def _check_stable(self, what: str) -> None:
        """Raise SimDiverged if MuJoCo has reset an unstable simulation since the last reset
        (its own reset zeroes the count, so a placement starts it afresh)."""
        if self.data.warning[self._mj.mjtWarning.mjWARN_BADQACC].number:
            said = f" (MuJoCo: {_last_warning})" if _last_warning else ""
            raise SimDiverged(
                f"the {self.variant} robot's simulation diverged in {what} at a "
                f"{self.params.timestep * 1000:g}-ms step: these parameters need a smaller "
                f"one{said}"
            )

    # stepping
    def _step(self, seconds: float) -> None:
        n = max(1, round(seconds / self.params.timestep))
        self._mj.mj_step(self.model, self.data, nstep=n)

    def markers(self) -> np.ndarray:
        """World positions of the 12 strut ends, (12, 3) in m."""
        return self.data.site_xpos[self._sites].copy()

    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        """Accelerometer (m/s^2, specific force) and gyroscope (rad/s) at the board's site."""
        s = self.data.sensordata
        return s[0:3].copy(), s[3:6].copy()

    def set_speeds(self, x: np.ndarray) -> None:
        """Motor commands on the paper's scale: 0 full backward, 0.5 stopped, 1 full forward."""
        x = check_speeds(x)
        self.data.ctrl[:3] = (2.0 * x - 1.0) * self._omega

    def stop(self) -> None:
        self.data.ctrl[:3] = 0.0

    def close(self) -> None:
        self.stop()

    def _place(self, rng: np.random.Generator) -> None:
        """Back to the settled shape, turned to a random heading, moved and jiggled a little."""
        d, m = self.data, self.model
        self._mj.mj_resetData(m, d)
        d.qpos[:] = self._settled_qpos
        heading = rng.uniform(-math.pi, math.pi) if self.noise else 0.0
        shift = rng.normal(0.0, 0.005, 2) if self.noise else np.zeros(2)
        c, s = math.cos(heading), math.sin(heading)
        rot = np.array([[c, -s], [s, c]])
        qrot = np.array([math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)])
        centre = np.mean(
            [d.qpos[m.jnt_qposadr[j] : m.jnt_qposadr[j] + 2] for j in self._free_joints], axis=0
        )
        for j in self._free_joints:
            a = m.jnt_qposadr[j]
            d.qpos[a : a + 2] = rot @ (d.qpos[a : a + 2] - centre) + centre + shift
            d.qpos[a + 3 : a + 7] = _quat_mul(qrot, d.qpos[a + 3 : a + 7])
        # rotor phases
        for j in range(m.njnt):
            if m.jnt_type[j] == self._mj.mjtJoint.mjJNT_HINGE:
                d.qpos[m.jnt_qposadr[j]] = rng.uniform(0, 2 * math.pi) if self.noise else 0.0
        if self.noise:
            # small parameter noise: floor friction and each motor's full speed
            m.geom_friction[:] = self._friction0 * rng.uniform(0.95, 1.05)
            self._omega_trial = self._omega * rng.uniform(0.97, 1.03, 3)
        else:
            m.geom_friction[:] = self._friction0
            self._omega_trial = self._omega
        self._step(RESETTLE_S)

    def place_for(self, attempt: int) -> None:
        """The operator's reset before a trial: placement and noise drawn from (seed, attempt)."""
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(attempt,)))
        self._place(rng)

    def targets(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, int]:
        """The motor commands of gait x, the kick-start's (or None) and its length in steps.

        The kick is the authors' (model v2: the robot's motor drivers do it; model v1 did not
        have it): motors above the threshold at full drive first."""
        target = (2.0 * x - 1.0) * self._omega_trial
        if self._v2 and self.params.kick_ms > 0:
            kicked = np.abs(2.0 * x - 1.0) > self.params.kick_threshold
            if kicked.any():
                kick = np.where(kicked, np.sign(target) * self._omega_trial, target)
                return target, kick, round(self.params.kick_ms / 1000 / self.params.timestep)
        return target, None, 0

    def trial(self, x: np.ndarray, attempt: int, duration_s: float = TRIAL_S) -> SimTrialResult:
        """The paper's trial: run x for 3 s, stop early on yaw, distance start to end / 3 s.

        The fast path of the campaigns and the calibration; tensegrity.robots.sim runs the
        same trial through RobotTrials, with the same result for the same seed (tested)."""
        x = check_speeds(x)
        self.place_for(attempt)
        rule = make_yaw_rule(self.yaw_rule, self.yaw_limit_rad)
        start = self.markers()
        zmin, zmax = start[:, 2].copy(), start[:, 2].copy()
        target, kick, kick_steps = self.targets(x)
        self.data.ctrl[:3] = target if kick is None else kick
        n_samples = round(duration_s * YAW_RATE_HZ)
        yaws = []
        stopped = False
        t0 = self.data.time
        step = 0
        for _ in range(n_samples):
            done = 0
            for end in self._frame_ends:
                last = end == self._frame_ends[-1]
                step = self._advance(end - done, step, kick_steps, target, sensors=last)
                done = end
                z = self.data.site_xpos[self._sites, 2]
                np.minimum(zmin, z, out=zmin)
                np.maximum(zmax, z, out=zmax)
            now = self.markers()
            yaw = planar_yaw(start, now)
            yaws.append(yaw)
            if rule.update(yaw):
                stopped = True
                break
        self.stop()
        self._check_stable(f"a trial of gait {x.tolist()}")
        elapsed = min(self.data.time - t0, duration_s)
        result = result_from_positions(
            start[:, :2].mean(0) * 100.0,
            self.markers()[:, :2].mean(0) * 100.0,
            stopped,
            elapsed,
            duration_s,
            turn_rad=wrap(planar_yaw(start, self.markers())),
        )
        markers = np.argsort(start[:, 2])[-4:]
        amplitude = float((zmax - zmin)[markers].max()) * 100.0
        return SimTrialResult(result, np.array(yaws), amplitude)

    def _advance(
        self, n: int, step: int, kick_steps: int, target: np.ndarray, sensors: bool = True
    ) -> int:
        """n steps on from `step` steps into a gait, ending its kick-start where it ends.

        All steps skip the sensors but the last when `sensors`: no trial reads them between
        its yaw samples (a quarter of a step's cost: the accelerometer needs the constraint
        forces propagated through the bodies), and the trajectory, the markers and the
        readings after it are those of stepping with the sensors on."""
        if step < kick_steps <= step + n:
            first = kick_steps - step
            self._steps(first, last=sensors and first == n)
            self.data.ctrl[:3] = target
            self._steps(n - first, last=sensors)
        else:
            self._steps(n, last=sensors)
        return step + n

    def _steps(self, n: int, last: bool) -> None:
        """n steps, the sensors off but in the last one when `last`."""
        if n <= 0:
            return
        mj, m, d = self._mj, self.model, self.data
        quiet = n - 1 if last else n
        if quiet:
            flags = int(m.opt.disableflags)
            m.opt.disableflags = flags | int(mj.mjtDisableBit.mjDSBL_SENSOR)
            try:
                mj.mj_step(m, d, nstep=quiet)
            finally:
                m.opt.disableflags = flags
        if last:
            mj.mj_step(m, d)


def record(
    robot: SimRobot, x: np.ndarray, seconds: float, rate_hz: float = 200.0, attempt: int = 0
) -> dict[str, np.ndarray]:
    """Run gait x and sample the IMU and the strut-end markers at rate_hz (the firmware's rate).

    Returns t (s), accel (m/s^2, specific force in the board's frame), gyro (rad/s, board frame),
    markers (m, world frame, (n, 12, 3)).
    """
    if not rate_hz > 0 or not seconds > 0:
        raise ValueError(f"seconds and rate_hz must be > 0, got {seconds!r}, {rate_hz!r}")
    steps = round(1.0 / rate_hz / robot.params.timestep)
    if steps < 1:
        raise ValueError(
            f"rate_hz {rate_hz} is above the simulation rate {1.0 / robot.params.timestep:.0f} Hz"
        )
    rng = np.random.default_rng(np.random.SeedSequence(robot.seed, spawn_key=(attempt,)))
    robot._place(rng)
    robot.set_speeds(x)
    n = round(seconds * rate_hz)
    t, acc, gyro, markers = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 12, 3))
    try:
        for i in range(n):
            robot._steps(steps, last=True)  # the sensors in the step sampled only
            t[i] = (i + 1) * steps * robot.params.timestep
            acc[i], gyro[i] = robot.imu()
            markers[i] = robot.markers()
    finally:
        robot.stop()
    return {"t": t, "accel": acc, "gyro": gyro, "markers": markers}
