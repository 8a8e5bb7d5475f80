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
from dataclasses import dataclass

import numpy as np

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
    """The robot in the floor's frame: centre (m), rotation body -> floor, planar yaw (rad)."""

    centre: np.ndarray
    R: np.ndarray
    yaw_rad: float
    ids: tuple[int, ...]
    rms_px: float


def robot_on_floor(robot: Fit, floor: Fit, markers: RobotMarkers) -> RobotOnFloor:
    R = floor.R.T @ robot.R
    centre = floor.R.T @ (robot.t - floor.t)
    ends = markers.ends()
    return RobotOnFloor(centre, R, planar_yaw_of(R, ends), robot.ids, robot.rms_px)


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
        #: how long a pose may tell a lone card's two mirror poses apart, and how far the
        #: robot may have gone meanwhile
        self.memory_s = 0.5
        self.max_jump_m = 0.025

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
        if self._last_robot is not None and abs(t - self._last_robot[0]) <= self.memory_s:
            self._velocity = (fit.t - self._last_robot[1].t) / max(t - self._last_robot[0], 1e-3)
        else:
            self._velocity = np.zeros(3)
        self._last_robot = (t, fit)
        return robot_on_floor(fit, self.floor, self.robot)

    def _predict(self, t: float):
        """The last pose, moved on at the speed between the last two to time t."""
        from dataclasses import replace

        t_last, fit = self._last_robot
        speed = self._velocity
        if not np.isfinite(speed).all() or np.linalg.norm(speed) > 0.5:
            speed = np.zeros(3)  # no robot of ours goes half a metre a second
        return replace(fit, t=fit.t + speed * (t - t_last))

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
