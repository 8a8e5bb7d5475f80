"""The camera's intrinsics and lens distortion, from views of the ChArUco board.

Calibration follows OpenCV's ChArUco tutorial: in each view the board's markers identify its
chessboard corners (CharucoDetector), and cv2.calibrateCamera fits the pinhole matrix and the
radial and tangential distortion (k1, k2, p1, p2, k3) to all views at once. A calibration is
refused, with the reason, when it cannot be trusted: too few usable views, corners that
cover too little of the image (the distortion away from them is a guess), or a reprojection
error above the limit (a bad view, a bent board, motion blur).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import VisionError, load_cv2
from .markers import CharucoSpec

FORMAT = "tensegrity-camera-calibration/1"
MIN_VIEWS = 8
MIN_CORNERS = 8  # per view: fewer constrain the pose too little
MAX_RMS_PX = 1.0
MIN_COVERAGE = 0.35  # the fraction of the image the views' corners span (their hull's cells)


@dataclass(frozen=True)
class Calibration:
    K: np.ndarray  # 3x3 pinhole matrix (px)
    dist: np.ndarray  # (5,) k1 k2 p1 p2 k3
    size: tuple[int, int]  # (width, height) of the frames it holds for
    rms_px: float = float("nan")
    views: int = 0
    coverage: float = float("nan")
    board: dict = field(default_factory=dict)

    def check_frame(self, frame: np.ndarray) -> None:
        h, w = frame.shape[:2]
        if (w, h) != tuple(self.size):
            raise VisionError(
                f"the camera gives {w}x{h} frames but the calibration is for "
                f"{self.size[0]}x{self.size[1]}: calibrate at the resolution the tracker uses"
            )

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "size": list(self.size),
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "rms_px": _finite(self.rms_px),
            "views": self.views,
            "coverage": _finite(self.coverage),
            "board": self.board,
        }

    def save(self, path: str | Path) -> Path:
        from ..journal.files import write_json_atomic

        path = Path(path)
        write_json_atomic(path, self.to_dict())
        return path


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None  # JSON has no NaN: an unmeasured figure is null


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def load(path: str | Path) -> Calibration:
    """A calibration file, or a VisionError saying what is wrong with it."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise VisionError(
            f"no camera calibration at {path}: make one with `tensegrity camera calibrate`"
        ) from None
    except (OSError, ValueError) as e:
        raise VisionError(f"{path} is no calibration file: {e}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise VisionError(f"{path} is no calibration file (format {FORMAT!r} expected)")
    expected = {
        "K": "a 3x3 array of numbers (the camera matrix)",
        "dist": "4, 5 or 8 numbers (the distortion coefficients)",
        "size": "two whole numbers of pixels, [width, height]",
    }
    for key, what in expected.items():
        if key not in data:
            raise VisionError(
                f"{path}: the calibration has no {key!r} ({what}); make it anew with "
                "`tensegrity camera calibrate`"
            )

    def garbled(key: str) -> VisionError:
        shown = repr(data[key])
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        return VisionError(
            f"{path}: the calibration's {key!r} must be {expected[key]}; found {shown}"
        )

    numbers = (int, float)
    try:
        K = np.array(data["K"], dtype=float)
    except (TypeError, ValueError):
        raise garbled("K") from None
    try:
        dist = np.array(data["dist"], dtype=float).ravel()
    except (TypeError, ValueError):
        raise garbled("dist") from None
    raw_size = data["size"]
    if not (
        isinstance(raw_size, list)
        and len(raw_size) == 2
        and all(isinstance(v, numbers) and not isinstance(v, bool) for v in raw_size)
        and all(v == int(v) and v > 0 for v in raw_size)
    ):
        raise garbled("size")
    size = (int(raw_size[0]), int(raw_size[1]))
    if K.shape != (3, 3):
        raise garbled("K")
    if dist.shape[0] not in (4, 5, 8):
        raise garbled("dist")
    if not (np.isfinite(K).all() and np.isfinite(dist).all()) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise VisionError(f"{path}: the calibration holds non-finite or non-positive numbers")
    return Calibration(
        K,
        dist,
        size,
        _num(data.get("rms_px")),
        int(data.get("views", 0)),
        _num(data.get("coverage")),
        dict(data.get("board", {})),
    )


def pinhole(width: int, height: int, fovy_deg: float) -> Calibration:
    """An ideal camera: no distortion, the principal point at the centre."""
    f = height / 2 / math.tan(math.radians(fovy_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    return Calibration(K, np.zeros(5), (width, height))


def _coverage(points: list[np.ndarray], size: tuple[int, int], cells: int = 8) -> float:
    """The fraction of an 8x8 grid over the image in which some view put a corner."""
    w, h = size
    hit = np.zeros((cells, cells), bool)
    for p in points:
        ix = np.clip((p[:, 0] / w * cells).astype(int), 0, cells - 1)
        iy = np.clip((p[:, 1] / h * cells).astype(int), 0, cells - 1)
        hit[iy, ix] = True
    return float(hit.mean())


def calibrate(
    frames: Iterable[np.ndarray],
    spec: CharucoSpec | None = None,
    max_rms_px: float = MAX_RMS_PX,
    min_views: int = MIN_VIEWS,
    min_coverage: float = MIN_COVERAGE,
) -> Calibration:
    """The calibration from frames showing the board, or a VisionError with the reason it is
    refused."""
    cv2 = load_cv2()
    spec = spec or CharucoSpec()
    board = spec.board()
    detector = cv2.aruco.CharucoDetector(board)
    obj_pts, img_pts, size, seen = [], [], None, 0
    for frame in frames:
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        h, w = gray.shape
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise VisionError(f"the views differ in size: {size[0]}x{size[1]} and {w}x{h}")
        seen += 1
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            continue
        obj, img = board.matchImagePoints(corners, ids)
        obj_pts.append(obj.reshape(-1, 3).astype(np.float32))
        img_pts.append(img.reshape(-1, 2).astype(np.float32))
    if size is None:
        raise VisionError("no views to calibrate from")
    if len(obj_pts) < min_views:
        raise VisionError(
            f"refused: the board was found in {len(obj_pts)} of {seen} views, at least "
            f"{min_views} are needed (show the whole board, tilted, in every part of the image)"
        )
    coverage = _coverage(img_pts, size)
    if coverage < min_coverage:
        raise VisionError(
            f"refused: the board's corners covered {coverage:.0%} of the image, at least "
            f"{min_coverage:.0%} are needed (move the board into the corners and edges)"
        )
    rms, K, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    if not math.isfinite(rms) or rms > max_rms_px:
        raise VisionError(
            f"refused: reprojection error {rms:.2f} px, above the limit {max_rms_px:g} px "
            "(blurred or bent views; hold the board still and flat)"
        )
    board_dict = {
        k: getattr(spec, k)
        for k in ("squares_x", "squares_y", "square_mm", "marker_mm", "first_id")
    }
    return Calibration(
        np.asarray(K, float),
        np.asarray(dist, float).ravel()[:5],
        size,
        float(rms),
        len(obj_pts),
        coverage,
        board_dict,
    )
