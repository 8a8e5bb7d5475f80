"""A simulated webcam over the simulated robot, as strict as a cheap real one.

MuJoCo renders the robot, carrying the printed cards of vision/markers.py as textures at the
middle of its struts, and the floor markers, from a camera looking down at the floor. Each
frame then goes through what a USB webcam does to it before any detector sees it:
- a global shutter open for `exposure_s`, rendered as the mean of `subframes` renders spread
  over the exposure, so the motors' 150-230 Hz vibration blurs the cards as it does a sensor;
- lens distortion: the renders are ideal pinhole pictures, a little wider than the frame, and
  each frame pixel samples the render where the distortion model (OpenCV's k1 k2 p1 p2 k3)
  says its ray came from; the tracker must undo it from its own calibration;
- uneven light (vignetting and a gradient across the view), the sensor's shot and read
  noise, 8-bit quantisation, and JPEG compression, as MJPEG webcams deliver frames.

The physics is the robot's own (SimRobot): the camera renders a copy of the model with the
cards and floor markers added as massless, contact-free geoms, into which each sub-frame's
joint positions are copied, so that the simulated trial is the same with or without a camera.
`SimCameraDriver` is the simulated robot driven like hardware (robots/sim.py) with the camera
running on its clock: the frames come at the camera's rate as the physics runs and are fed to
the tracker as a video source, timestamped at their exposure's middle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..robots.sim import SimDriver
from .scene import Scene, decorate

#: a cheap webcam's barrel distortion (k1 k2 p1 p2 k3), of the size calibrations of 60-degree
#: USB webcams give
WEBCAM_DISTORTION = (-0.12, 0.03, 0.0007, -0.0005, 0.0)


@dataclass(frozen=True)
class WebcamSpec:
    width: int = 1280
    height: int = 720
    fps: float = 30.0
    exposure_s: float = 0.016
    subframes: int = 4
    #: where it hangs: straight over the floor's origin, looking down
    height_m: float = 0.55
    fovy_deg: float = 55.0  # of the pinhole before distortion
    distortion: tuple[float, ...] = WEBCAM_DISTORTION
    read_noise_dn: float = 1.5
    shot_noise: float = 0.35  # sd of the shot noise at 1 DN, in DN: sd = shot_noise sqrt(I)
    jpeg_quality: int = 80
    vignetting: float = 0.25  # brightness lost at the corners
    gradient: float = 0.15  # a window on one side: brightness over the width
    seed: int = 0

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"frame size {self.width}x{self.height} is out of 16..4096")
        if not 0 < self.fps <= 240:
            raise ValueError(f"fps must be in (0, 240], got {self.fps:g}")
        if not 0 < self.exposure_s <= 1 / self.fps:
            raise ValueError(f"exposure_s must be in (0, 1/fps], got {self.exposure_s:g}")
        if not 1 <= self.subframes <= 64:
            raise ValueError(f"subframes must be in 1..64, got {self.subframes}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")

    def calibration(self):
        """The camera's true intrinsics and distortion (what a perfect calibration finds)."""
        from ..vision.calibration import pinhole

        ideal = pinhole(self.width, self.height, self.fovy_deg)
        return replace(ideal, dist=np.array(self.distortion, dtype=float))

    def with_(self, **changes) -> WebcamSpec:
        return replace(self, **changes)


def _ideal_rays(spec: WebcamSpec) -> np.ndarray:
    """For every frame pixel, the ideal (pinhole) image point its light came through, in px
    of the frame's focal length about the frame's centre, (h, w, 2)."""
    from ..vision import load_cv2

    cv2 = load_cv2()
    truth = spec.calibration()
    u, v = np.meshgrid(
        np.arange(spec.width, dtype=np.float32), np.arange(spec.height, dtype=np.float32)
    )
    pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(pts, truth.K, truth.dist).reshape(spec.height, spec.width, 2)
    return ideal * truth.K[0, 0]


def render_size(spec: WebcamSpec) -> tuple[int, int]:
    """The render: wide enough that every frame pixel's ray falls inside it."""
    rays = _ideal_rays(spec)
    half_w = float(np.abs(rays[..., 0]).max()) + 2
    half_h = float(np.abs(rays[..., 1]).max()) + 2
    return 2 * math.ceil(max(half_w, spec.width / 2)), 2 * math.ceil(max(half_h, spec.height / 2))


def render_fovy(spec: WebcamSpec) -> float:
    """The render's vertical field: the frame's pinhole focal length over the wider render."""
    f = spec.height / 2 / math.tan(math.radians(spec.fovy_deg) / 2)
    return math.degrees(2 * math.atan(render_size(spec)[1] / 2 / f))


class SimCamera:
    """Frames of a SimRobot as the webcam of `spec` delivers them (BGR, uint8)."""

    def __init__(self, robot, spec: WebcamSpec | None = None, scene: Scene | None = None) -> None:
        from ..vision import load_cv2
        from . import load_mujoco
        from .render import gl_context
        from .robot import model_xml

        self.cv2 = load_cv2()
        self.mj = mujoco = load_mujoco()
        self.spec = spec = spec or WebcamSpec()
        self.robot = robot
        xml, assets = decorate(
            model_xml(robot.params, robot.variant),
            robot,
            spec.height_m,
            render_fovy(spec),
            scene or Scene(),
        )
        self.model = mujoco.MjModel.from_xml_string(xml, assets)
        if self.model.nq != robot.model.nq:
            raise RuntimeError("the camera's model does not match the robot's joints")
        self.data = mujoco.MjData(self.model)
        rw, rh = render_size(spec)
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, rw)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, rh)
        self._context = gl_context(rw, rh)
        self._scene = mujoco.MjvScene(self.model, maxgeom=500)
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_HAZE"):
            self._scene.flags[getattr(mujoco.mjtRndFlag, flag)] = False
        self._con = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "webcam")
        self._opt, self._perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self._viewport = mujoco.MjrRect(0, 0, rw, rh)
        self._rgb = np.empty((rh, rw, 3), np.uint8)
        self._sites = np.array(
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"end{i}") for i in range(12)]
        )
        self._free = [
            self.model.jnt_qposadr[j]
            for j in range(self.model.njnt)
            if self.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
        ]
        self._f = spec.calibration().K[0, 0]
        self._background = None
        self._maps = self._distortion_maps()
        self._light = self._light_field()
        self.cv2.setRNGSeed(spec.seed)
        self._board_mocap = 0

    def _distortion_maps(self):
        rays = _ideal_rays(self.spec)
        rw, rh = render_size(self.spec)
        mx = (rays[..., 0] + (rw - 1) / 2).astype(np.float32)
        my = (rays[..., 1] + (rh - 1) / 2).astype(np.float32)
        return self.cv2.convertMaps(mx, my, self.cv2.CV_16SC2)

    def _light_field(self) -> np.ndarray:
        s = self.spec
        y, x = np.mgrid[0 : s.height, 0 : s.width].astype(np.float32)
        r2 = ((x - s.width / 2) ** 2 + (y - s.height / 2) ** 2) / (
            (s.width / 2) ** 2 + (s.height / 2) ** 2
        )
        gain = (1 - s.vignetting * r2) * (1 - s.gradient / 2 + s.gradient * x / s.width)
        return np.repeat(gain[..., None], 3, axis=2).astype(np.float32)

    def close(self) -> None:
        self._con.free()
        self._context.free()

    # rendering
    def _pose(self, qpos: np.ndarray) -> None:
        mj, d = self.mj, self.data
        d.qpos[:] = qpos
        mj.mj_kinematics(self.model, d)
        mj.mj_comPos(self.model, d)
        mj.mj_tendon(self.model, d)  # the springs' paths: they cross the cards as on the robot
        mj.mj_camlight(self.model, d)

    def render(self, qpos: np.ndarray, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """One ideal pinhole render of the robot in joint positions qpos (RGB uint8), of the
        whole view or of the render's pixels box = (col0, col1, row0, row1): the same picture,
        through an off-centre part of the same frustum."""
        mj = self.mj
        self._pose(qpos)
        mj.mjv_updateScene(
            self.model,
            self.data,
            self._opt,
            self._perturb,
            self._cam,
            mj.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        if box is None:
            mj.mjr_render(self._viewport, self._scene, self._con)
            mj.mjr_readPixels(self._rgb, None, self._viewport, self._con)
            return self._rgb[::-1]
        c0, c1, r0, r1 = box
        rh, rw = self._rgb.shape[:2]
        top = self._scene.camera[0].frustum_top
        half_w = top * rw / rh
        left, right = -half_w + c0 * 2 * half_w / rw, -half_w + c1 * 2 * half_w / rw
        for cam in self._scene.camera:  # both eyes of the (mono) scene
            cam.frustum_center = (left + right) / 2
            cam.frustum_width = (right - left) / 2
            cam.frustum_top = top - r0 * 2 * top / rh
            cam.frustum_bottom = top - r1 * 2 * top / rh
        viewport = mj.MjrRect(0, 0, c1 - c0, r1 - r0)
        out = np.empty((r1 - r0, c1 - c0, 3), np.uint8)
        mj.mjr_render(viewport, self._scene, self._con)
        mj.mjr_readPixels(out, None, viewport, self._con)
        return out[::-1]

    def _robot_box(self, qposes: list[np.ndarray], pad_px: int = 24):
        """The render pixels the robot can cover in any of qposes (its ends, cards and feet
        within pad_px), or None if it reaches the render's edge."""
        rh, rw = self._rgb.shape[:2]
        h = self.spec.height_m
        pts = []
        for q in qposes:
            self._pose(q)
            pts.append(self.data.site_xpos[self._sites])
        p = np.concatenate(pts)
        depth = np.maximum(h - p[:, 2], 1e-3)
        col = (rw - 1) / 2 + self._f * p[:, 0] / depth
        row = (rh - 1) / 2 - self._f * p[:, 1] / depth
        c0, c1 = int(col.min()) - pad_px, int(col.max()) + pad_px + 1
        r0, r1 = int(row.min()) - pad_px, int(row.max()) + pad_px + 1
        if c0 < 0 or r0 < 0 or c1 > rw or r1 > rh:
            return None
        return c0, c1, r0, r1

    def background(self) -> np.ndarray:
        """The view without the robot (float32): the floor and its markers do not move and
        cast no shadow, so each frame is this with the robot's part rendered over it."""
        if self._background is None:
            q = self.robot.data.qpos.copy()
            for a in self._free:
                q[a + 2] += 100.0  # far behind the camera
            self._background = self.render(q).astype(np.float32)
        return self._background

    def expose(self, qposes: list[np.ndarray], encoded: bool = False):
        """The frame whose exposure saw the robot at each of qposes in turn."""
        cv2 = self.cv2
        box = self._robot_box(qposes)
        if box is None:  # the robot at the edge of the view: whole renders
            acc = np.zeros(self._rgb.shape, np.float32)
            for q in qposes:
                cv2.accumulate(self.render(q), acc)
            acc *= 1.0 / len(qposes)
            return self.develop(acc, encoded)
        c0, c1, r0, r1 = box
        part = np.zeros((r1 - r0, c1 - c0, 3), np.float32)
        for q in qposes:
            cv2.accumulate(self.render(q, box), part)
        acc = self.background().copy()
        acc[r0:r1, c0:c1] = part * (1.0 / len(qposes))
        return self.develop(acc, encoded)

    def develop(self, linear: np.ndarray, encoded: bool = False):
        """What the webcam does to the light: lens, light, noise, 8 bits, JPEG (BGR out; or the
        JPEG's bytes, as an MJPEG camera sends them)."""
        cv2, s = self.cv2, self.spec
        img = cv2.remap(linear, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        cv2.multiply(img, self._light, dst=img)
        # shot noise grows with the light, read noise does not: sd^2 = read^2 + shot^2 I
        sd = cv2.sqrt(cv2.add(cv2.multiply(img, s.shot_noise**2), s.read_noise_dn**2))
        noise = np.empty_like(img)
        cv2.randn(noise, 0.0, 1.0)
        img = cv2.add(img, cv2.multiply(noise, sd))
        img = cv2.convertScaleAbs(cv2.max(img, 0.0))  # rounds and saturates to 8 bits
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, s.jpeg_quality]
        )
        if encoded:
            return buf.tobytes()
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)

    def board_view(self, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """A frame of the calibration board held at pos (m), turned by quat (w x y z)."""
        self.data.mocap_pos[self._board_mocap] = pos
        self.data.mocap_quat[self._board_mocap] = quat
        try:
            self._background = None
            return self.develop(self.render(self.robot.data.qpos).astype(np.float32))
        finally:
            self.data.mocap_pos[self._board_mocap] = (0, 0, -1)

    def board_views(self, n: int = 24, seed: int = 0) -> list[np.ndarray]:
        """n views of the board, held tilted at random over the whole image, as a person would
        show it to the camera for `tensegrity camera calibrate`."""
        rng = np.random.default_rng(seed)
        s = self.spec
        views = []
        tan_x = math.tan(math.radians(s.fovy_deg) / 2) * s.width / s.height
        tan_y = math.tan(math.radians(s.fovy_deg) / 2)
        while len(views) < n:
            depth = rng.uniform(0.25, 0.45)  # from the camera
            x = rng.uniform(-0.75, 0.75) * tan_x * depth
            y = rng.uniform(-0.75, 0.75) * tan_y * depth
            axis = rng.normal(size=3)
            axis[2] *= 0.3
            axis /= np.linalg.norm(axis)
            angle = rng.uniform(0.15, 0.6)
            spin = rng.uniform(-math.pi, math.pi)
            qs = np.array([math.cos(spin / 2), 0, 0, math.sin(spin / 2)])
            qt = np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]
            q = np.zeros(4)
            self.mj.mju_mulQuat(q, qt, qs)
            views.append(self.board_view(np.array([x, y, s.height_m - depth]), q))
        return views


class SimCameraDriver(SimDriver):
    """The simulated robot driven like hardware, with the webcam running on its clock: every
    frame's sub-frames are taken as the physics passes their times, and each finished frame
    goes to `sink(t, frame)`, t the middle of its exposure (simulated seconds)."""

    def __init__(self, robot, camera: SimCamera, sink=None, pre_roll_s: float = 0.3) -> None:
        super().__init__(robot)
        self.camera = camera
        self.sink = sink
        self.pre_roll_s = pre_roll_s
        self._pending: list[np.ndarray] = []
        self._frame_end: float | None = None
        self.frames = 0
        self._epoch = 0.0
        #: the strut ends (12, 3) when the gait last started and stopped: the ground truth
        self.ends_at_start: np.ndarray | None = None
        self.ends_at_stop: np.ndarray | None = None
        self.t_start = self.t_stop = float("nan")

    def now(self) -> float:
        """The simulated time, never going back: each placement of the robot restarts the
        physics' clock, and the camera's clock goes on from where it was."""
        return self._epoch + float(self.robot.data.time)

    def _schedule(self) -> None:
        """The next frame on the camera's grid that has not begun."""
        period = 1.0 / self.camera.spec.fps
        now = self.now()
        k = math.ceil((now + self.camera.spec.exposure_s) / period - 1e-9)
        self._frame_end = k * period
        self._pending = []

    def _samples(self) -> list[float]:
        s = self.camera.spec
        start = self._frame_end - s.exposure_s
        return [start + (j + 0.5) * s.exposure_s / s.subframes for j in range(s.subframes)]

    def reset_for_trial(self, attempt: int) -> None:
        before = self.now()
        super().reset_for_trial(attempt)
        self._epoch = before + 1.0 - float(self.robot.data.time)  # the person's second
        self._schedule()  # the robot was moved by hand: no frame spans the move
        if self.pre_roll_s > 0:
            self.hold(self.pre_roll_s)  # the camera sees it at rest before the gait starts

    def hold(self, seconds: float) -> None:
        dt = self.robot.params.timestep
        n_total = max(0, round(seconds / dt))
        if self._frame_end is None:
            self._schedule()
        done = 0
        while done < n_total:
            samples = self._samples()
            t_next = samples[len(self._pending)]
            n = max(0, round((t_next - self.now()) / dt))
            if done + n > n_total:
                self._step_n(n_total - done)
                return
            self._step_n(n)
            done += n
            self._pending.append(self.robot.data.qpos.copy())
            if len(self._pending) == len(samples):
                frame = self.camera.expose(self._pending)
                t_mid = self._frame_end - self.camera.spec.exposure_s / 2
                self.frames += 1
                period = 1.0 / self.camera.spec.fps
                self._frame_end += period
                self._pending = []
                if self.sink is not None:
                    self.sink(t_mid, frame)

    def set_speeds(self, x) -> None:
        self.ends_at_start, self.t_start = self.robot.markers(), self.now()
        super().set_speeds(x)

    def stop(self) -> None:
        self.ends_at_stop, self.t_stop = self.robot.markers(), self.now()
        super().stop()

    def _step_n(self, n: int) -> None:
        if n > 0:
            self._step = self.robot._advance(n, self._step, self._kick_steps, self._target)
