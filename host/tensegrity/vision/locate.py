"""From a frame to the robot on the floor: detect the markers, hold the floor's pose, fit the
robot's (struts.py), and express it in the floor's frame.

The floor's pose is a rigid fit of its markers' corners (IPPE for a plane, then
Levenberg-Marquardt on the reprojection error through the calibrated lens model). The robot's
fit is held to its resting height above the floor by one soft equation (HeightPrior): a card
of 20-30 px fixes its place on the image well and its distance from the camera poorly, and
along an oblique line of sight that error would become a distance on the floor. A fit whose
corners miss their markers by more than a few pixels is no fit: a wrong pose is worse than none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..trackers import wrap
from . import dictionary, load_cv2
from .calibration import Calibration
from .markers import FloorMarkers, RobotMarkers


class Detector:
    """ArUco detection with sub-pixel corners, for one dictionary."""

    def __init__(self) -> None:
        cv2 = load_cv2()
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = 3
        params.cornerRefinementMinAccuracy = 0.01
        self._cv2 = cv2
        self._detector = cv2.aruco.ArucoDetector(dictionary(), params)

    def gray(self, frame: np.ndarray) -> np.ndarray:
        if frame.ndim == 3:
            return self._cv2.cvtColor(frame, self._cv2.COLOR_BGR2GRAY)
        return frame

    def detect(self, frame: np.ndarray) -> dict[int, np.ndarray]:
        """marker id -> its corners (4, 2) in pixels, for every marker found in frame."""
        corners, ids, _ = self._detector.detectMarkers(self.gray(frame))
        if ids is None:
            return {}
        out: dict[int, np.ndarray] = {}
        for i, c in zip(ids.ravel(), corners, strict=False):
            out.setdefault(int(i), c.reshape(4, 2).astype(np.float64))
        return out


@dataclass(frozen=True)
class Fit:
    """A rigid pose seen by the camera: x_camera = R x_object + t (m); rms in pixels."""

    R: np.ndarray
    t: np.ndarray
    rms_px: float
    ids: tuple[int, ...]


def _rodrigues(rvec: np.ndarray) -> np.ndarray:
    cv2 = load_cv2()
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


def _rms(obj, img, R, t, calib: Calibration) -> np.ndarray:
    """Per-point reprojection error (px)."""
    cv2 = load_cv2()
    rvec = cv2.Rodrigues(R)[0]
    proj, _ = cv2.projectPoints(obj, rvec, t.reshape(3, 1), calib.K, calib.dist)
    return np.linalg.norm(proj.reshape(-1, 2) - img, axis=1)


@dataclass(frozen=True)
class HeightPrior:
    """What is known of the object's height above the floor: its centre at z0 (m) in the floor's
    frame, give or take sigma. A card of 20 px seen at 55 degrees fixes its place on the image
    well and its distance from the camera poorly; along an oblique line of sight that error
    would become a distance on the floor. The robot's centre stays within a few mm of its
    resting height, so this one soft equation holds the fit to the floor."""

    floor_R: np.ndarray  # the floor in the camera's frame
    floor_t: np.ndarray
    z0: float
    sigma: float = 0.005
    px: float = 1.0  # one sigma of height weighs as much as one pixel of reprojection

    def height(self, t: np.ndarray) -> float:
        return float(self.floor_R[:, 2] @ (t - self.floor_t))


def _refine(obj, img, R, t, calib):
    """Levenberg-Marquardt on the reprojection error, from (R, t)."""
    cv2 = load_cv2()
    rvec, tvec = cv2.Rodrigues(R)[0], t.reshape(3, 1).copy()
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, calib.K, calib.dist, rvec, tvec)
    return _rodrigues(rvec), tvec.ravel()


def fit_markers(
    layout: dict[int, np.ndarray],
    seen: dict[int, np.ndarray],
    calib: Calibration,
    max_rms_px: float = 2.5,
) -> Fit | None:
    """The rigid pose of coplanar markers (the floor's: layout is id -> corners in the plane's
    frame) from the ones seen; None if none is seen or no pose explains their corners within
    max_rms_px."""
    cv2 = load_cv2()
    ids = [i for i in layout if i in seen]
    while ids:
        obj = np.concatenate([layout[i] for i in ids]).astype(np.float64)
        img = np.concatenate([seen[i] for i in ids]).astype(np.float64)
        # planar points: IPPE's two mirror solutions, each refined, the better kept
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
            obj, img, calib.K, calib.dist, flags=cv2.SOLVEPNP_IPPE
        )
        scored = []
        for r, t in zip(rvecs, tvecs, strict=False):
            R, t = _rodrigues(r), np.asarray(t).ravel()
            if t[2] <= 0:
                continue  # behind the camera
            R, t = _refine(obj, img, R, t, calib)
            err = _rms(obj, img, R, t, calib)
            scored.append((float(np.sqrt(np.mean(err**2))), R, t, err))
        if not scored:
            return None
        rms, R, t, err = min(scored, key=lambda s: s[0])
        if rms <= max_rms_px:
            return Fit(R, t, rms, tuple(ids))
        if len(ids) < 2:
            return None
        per_marker = np.sqrt((err.reshape(-1, 4) ** 2).mean(1))
        ids.pop(int(np.argmax(per_marker)))  # the marker that disagrees most goes; fit again
    return None


@dataclass(frozen=True)
class RobotOnFloor:
    """The robot in the floor's frame: centre (m), rotation body -> floor, planar yaw (rad);
    one standard deviation of the centre on the floor (m, the root of the x and y variances'
    sum) and of the yaw (rad), from the fit's covariance; `track` counts the times the robot
    was found afresh (a pose followed from the last one keeps its track)."""

    centre: np.ndarray
    R: np.ndarray
    yaw_rad: float
    ids: tuple[int, ...]
    rms_px: float
    sd_m: float = math.inf
    yaw_sd_rad: float = math.inf
    track: int = 0


def robot_on_floor(robot, floor: Fit, markers: RobotMarkers, track: int = 0) -> RobotOnFloor:
    R = floor.R.T @ robot.R
    centre = floor.R.T @ (robot.t - floor.t)
    ends = markers.ends()
    yaw = planar_yaw_of(R, ends)
    sd, yaw_sd = math.inf, math.inf
    cov = getattr(robot, "cov", None)
    if cov is not None and np.isfinite(cov).all():
        # the centre: linear in t; the yaw: its gradient over the rotation vector, numerically
        c_xy = floor.R.T[:2] @ cov[3:, 3:] @ floor.R.T[:2].T
        sd = math.sqrt(max(float(np.trace(c_xy)), 0.0))
        cv2 = load_cv2()
        rvec = cv2.Rodrigues(robot.R)[0].ravel()
        g = np.empty(3)
        for j in range(3):
            dr = np.zeros(3)
            dr[j] = 1e-6
            Rj = floor.R.T @ cv2.Rodrigues((rvec + dr).reshape(3, 1))[0]
            g[j] = wrap(planar_yaw_of(Rj, ends) - yaw) / 1e-6
        yaw_sd = math.sqrt(max(float(g @ cov[:3, :3] @ g), 0.0))
    return RobotOnFloor(centre, R, yaw, robot.ids, robot.rms_px, sd, yaw_sd, track)


def planar_yaw_of(R: np.ndarray, ends: np.ndarray) -> float:
    """The robot's heading: the rotation about the floor's normal that best maps its ends as
    built (the robot's frame) onto its ends turned by R (2-D Kabsch, as the ground truth)."""
    from ..sim.geometry import planar_yaw

    return planar_yaw(ends, ends @ R.T)


def planar_turn(ends: np.ndarray, R0: np.ndarray, R1: np.ndarray) -> float:
    """The turn about the floor's normal from the robot turned by R0 to it turned by R1."""
    from ..sim.geometry import planar_yaw

    return planar_yaw(ends @ R0.T, ends @ R1.T)


def find_feet(gray: np.ndarray, radius_px: float) -> np.ndarray:
    """Centres (n, 2) of the bright, round blobs about radius_px across (the feet): the
    brightest pixels, opened by a disc of most of a foot (which removes the springs and any
    thinner glint), in components of a foot's area, round and filling their box as a disc."""
    cv2 = load_cv2()
    top = float(np.percentile(gray, 99.5))
    _, mask = cv2.threshold(gray, 0.75 * top, 255, cv2.THRESH_BINARY)
    k = max(3, int(round(1.2 * radius_px)) | 1)
    mask = cv2.morphologyEx(
        mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    )
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask)
    area = math.pi * radius_px**2
    keep = []
    for i in range(1, n):
        x, y, w, h, a = stats[i]
        if not 0.3 * area <= a <= 2.0 * area:
            continue
        if not 0.65 <= w / max(h, 1) <= 1.55 or not 0.55 <= a / (w * h) <= 0.95:
            continue  # not round: a card's white back, a spring's glint
        keep.append(centroids[i])
    return np.array(keep).reshape(-1, 2)


#: the robot's spin is taken over this long (s), and trusted up to MAX_SPIN_RAD_S
SPIN_S = 0.15
MAX_SPIN_RAD_S = 12.0
#: a robot unseen (beyond the camera's frame interval) while it turned by more than this at
#: its last spin is not followed on: it must be found afresh
MAX_BLIND_TURN_RAD = 0.25


class Locator:
    """Frames in, robot poses on the floor out, for one camera, floor and robot."""

    def __init__(self, calib: Calibration, robot: RobotMarkers, floor: FloorMarkers) -> None:
        self.calib = calib
        self.robot = robot
        self.floor_markers = floor
        self.detector = Detector()
        self._floor_layout = floor.corners()
        from .struts import StrutFitter

        self._struts = StrutFitter(robot, calib)
        self.floor: Fit | None = None
        self._last_robot: tuple[float, Fit] | None = None
        self._velocity = np.zeros(3)  # of the robot's centre in the camera's frame, m/s
        self._spin = np.zeros(3)  # its rotation vector per second, in the camera's frame
        self._recent: list[tuple[float, object]] = []  # the fits of the last SPIN_S
        self._period = 1 / 30  # the shortest interval between fits lately: the frame interval
        #: how long a pose may tell a lone card's two mirror poses apart, and how far the
        #: robot may have gone meanwhile
        self.memory_s = 0.5
        self.max_jump_m = 0.025
        #: a pose less certain than this (one sd of the centre on the floor, of the yaw) is
        #: not taken: a pose from cards and feet has about 0.5-1 mm and 0.02-0.05 rad, one
        #: from six feet alone (the robot moving, its cards blurred) 2 mm and 0.09 rad, one
        #: from four feet twice that
        self.max_sd_m = 0.003
        self.max_yaw_sd_rad = 0.12
        #: how many times the robot has been found afresh (RobotOnFloor.track)
        self.track = 0

    def detect(self, frame: np.ndarray) -> dict[int, np.ndarray]:
        return self.detector.detect(frame)

    def fit_floor(self, seen: dict[int, np.ndarray]) -> Fit | None:
        return fit_markers(self._floor_layout, seen, self.calib)

    def feet(self, frame: np.ndarray) -> np.ndarray | None:
        """The bright round blobs near where the last pose puts the robot: its white feet on a
        dark floor, (n, 2) px; None without a recent pose."""
        if self._last_robot is None or self.floor is None:
            return None
        cv2 = load_cv2()
        fit = self._last_robot[1]
        rvec = cv2.Rodrigues(fit.R)[0]
        ends = self._struts.ends_at_feet
        p, _ = cv2.projectPoints(ends, rvec, fit.t.reshape(3, 1), self.calib.K, self.calib.dist)
        p = p.reshape(-1, 2)
        h, w = frame.shape[:2]
        pad = 60
        c0, r0 = max(0, int(p[:, 0].min()) - pad), max(0, int(p[:, 1].min()) - pad)
        c1, r1 = min(w, int(p[:, 0].max()) + pad), min(h, int(p[:, 1].max()) + pad)
        if c1 <= c0 or r1 <= r0:
            return None
        gray = self.detector.gray(frame[r0:r1, c0:c1])
        depth = float(np.median((ends @ fit.R.T + fit.t)[:, 2]))
        radius = self.calib.K[0, 0] * self._struts.foot_m / depth
        return find_feet(gray, radius) + np.array([c0, r0])

    def locate(
        self, seen: dict[int, np.ndarray], t: float = 0.0, frame: np.ndarray | None = None
    ) -> RobotOnFloor | None:
        """The robot from one frame's detections (taken at t), on the held floor; None if
        not seen."""
        if self.floor is None:
            return None
        last, gap = None, 0.0
        if self._last_robot is not None and abs(t - self._last_robot[0]) <= self.memory_s:
            last, gap = self._predict(t), abs(t - self._last_robot[0])
            blind = gap - self._period  # beyond the camera's own frame interval
            if blind > 0 and np.linalg.norm(self._spin) * blind > MAX_BLIND_TURN_RAD:
                # unseen while it spun: where its identical feet went is a guess (a turn by a
                # third of the robot's symmetry puts other feet where these were), so the
                # track ends here, and the robot must be found afresh
                last = None
        prior = HeightPrior(self.floor.R, self.floor.t, self.robot.rest_height_m())
        blobs = self.feet(frame) if (frame is not None and last is not None) else None
        # the feet are looked for within 10 px of where the last pose, carried on at its
        # speed, puts them, and further after a longer gap (a slow camera, a missed frame)
        gate = 10.0 * max(1.0, gap * 30.0) ** 0.5
        fit = self._struts.fit(seen, prior, last, blobs=blobs, gate_px=gate)
        if fit is None:
            return None
        if (
            len(fit.ids) == 1
            and last is not None
            and np.linalg.norm(fit.t - last.t) > self.max_jump_m
        ):
            return None  # a lone card's pose that jumps: its mirror, most likely
        fix = robot_on_floor(fit, self.floor, self.robot, self.track)
        if fix.sd_m > self.max_sd_m or fix.yaw_sd_rad > self.max_yaw_sd_rad:
            return None  # a pose this uncertain is no pose
        if last is None:
            self.track += 1  # found afresh: the path from any earlier pose is not known
        elif not any(isinstance(i, str) for i in fit.ids):
            # found from its cards alone, the feet lost: the same track only if the cards put
            # it where the track was going (else the track, or this fit, went wrong)
            ahead = robot_on_floor(last, self.floor, self.robot)
            if (
                np.linalg.norm(fix.centre[:2] - ahead.centre[:2]) > self.max_jump_m / 5
                or abs(wrap(fix.yaw_rad - ahead.yaw_rad)) > 0.05
            ):
                self.track += 1
        fix = replace(fix, track=self.track)
        self._motion(t, fit, continued=last is not None)
        self._last_robot = (t, fit)
        return fix

    def _motion(self, t: float, fit, continued: bool) -> None:
        """The robot's velocity and spin, from its fits over the last SPIN_S (a pose from one
        frame is good to 0.02-0.09 rad: spin from consecutive frames would be noise)."""
        if not continued:
            self._recent = []
        if self._recent and t > self._recent[-1][0]:
            dt = t - self._recent[-1][0]
            self._period = dt if dt < self._period else 0.9 * self._period + 0.1 * dt
        self._recent = [(tp, f) for tp, f in self._recent if tp >= t - SPIN_S] + [(t, fit)]
        t0, first = self._recent[0]
        if t - t0 < 1e-3:
            self._velocity, self._spin = np.zeros(3), np.zeros(3)
            return
        self._velocity = (fit.t - first.t) / (t - t0)
        cv2 = load_cv2()
        self._spin = cv2.Rodrigues(fit.R @ first.R.T)[0].ravel() / (t - t0)

    def locate_afresh(self, seen: dict[int, np.ndarray]) -> RobotOnFloor | None:
        """The robot from its cards alone, owing nothing to earlier poses or to the feet (as
        when it is first found); None if the cards do not fix it. Changes nothing held."""
        if self.floor is None:
            return None
        prior = HeightPrior(self.floor.R, self.floor.t, self.robot.rest_height_m())
        fit = self._struts.fit(seen, prior, None)
        if fit is None:
            return None
        fix = robot_on_floor(fit, self.floor, self.robot)
        if fix.sd_m > self.max_sd_m or fix.yaw_sd_rad > self.max_yaw_sd_rad:
            return None
        return fix

    def _predict(self, t: float):
        """The last pose, moved on at the speed between the last two to time t."""
        t_last, fit = self._last_robot
        speed, spin = self._velocity, self._spin
        if not np.isfinite(speed).all() or np.linalg.norm(speed) > 0.5:
            speed = np.zeros(3)  # no robot of ours goes half a metre a second
        if not np.isfinite(spin).all() or np.linalg.norm(spin) > MAX_SPIN_RAD_S:
            spin = np.zeros(3)
        dt = t - t_last
        turn = load_cv2().Rodrigues((spin * dt).reshape(3, 1))[0]
        # turned about its centre: the centre moves on, the rest turns with the spin
        return replace(fit, R=turn @ fit.R, t=fit.t + speed * dt)

    def floor_error_px(self, seen: dict[int, np.ndarray]) -> float | None:
        """How far the visible floor markers lie from where the held floor puts them (px)."""
        if self.floor is None:
            return None
        ids = [i for i in self._floor_layout if i in seen]
        if not ids:
            return None
        obj = np.concatenate([self._floor_layout[i] for i in ids])
        img = np.concatenate([seen[i] for i in ids])
        return float(np.median(_rms(obj, img, self.floor.R, self.floor.t, self.calib)))
