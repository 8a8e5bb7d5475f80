"""What `tensegrity camera check` decides: a setup that would measure trials wrong, or refuse
most of them, fails here first, with the figure, the limit and what to change.

Each check reads what the tracker saw of the robot at rest over a few seconds (its poses, the
last frame and its detections) and gives a Verdict. The limits come from the tracker:
- cards: ArUco 4x4 markers have 6 modules across, border included; with modules under about
  2.7 px (a 16-px card, its median side as seen: the cards on the robot's slopes are
  foreshortened) the detector misses them on most struts, and the robot is not found at rest
  (its start pose comes from its cards);
- feet: while the motors run the cards blur and the robot is followed by its white feet: a
  foot under 2 px in radius is opened away with the springs (locate.find_feet), and a floor
  nearly as bright as the feet gives no blobs, or blobs that are not feet;
- at rest: a robot located in under 90% of its frames, or whose pose jitters from frame to
  frame by more than 1.5 mm or 0.05 rad (a good setup: 0.5 mm and 0.026 rad; a trial's yaw is
  averaged over the frames at rest either side), measures trials no better;
- the calibration: over 1 px of reprojection error puts the floor and the robot off by as much;
- the frame rate: a moving robot is followed from frame to frame by its identical feet; under
  12 frames a second a full-speed gait turns by a third of the robot's symmetry between frames
  and its trials are refused (15 fps: 6 of 8 gaits measured; 5 fps: none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import load_cv2

MIN_CARD_PX = 16.0
MIN_FOOT_RADIUS_PX = 2.0
#: the feet's brightness over the floor's around the robot, at least (8-bit grey levels)
MIN_FOOT_CONTRAST = 60.0
MIN_LOCATED = 0.9
MAX_JITTER_MM = 1.5
MAX_YAW_JITTER_RAD = 0.05
MAX_CALIBRATION_PX = 1.0
#: frames a second, at least: the moving robot is followed from frame to frame by its feet
MIN_FPS = 12.0


@dataclass(frozen=True)
class Verdict:
    name: str
    ok: bool
    figure: str  # what was measured, in words and units
    advice: str = ""  # what to change, when not ok

    def line(self) -> str:
        text = f"{'PASS' if self.ok else 'FAIL'} {self.name}: {self.figure}"
        return text if self.ok or not self.advice else f"{text}: {self.advice}"


def card_side_px(detections: dict[int, np.ndarray], ids) -> float | None:
    """The median side of the robot's cards seen (px), or None if none is seen."""
    sides = [
        float(np.linalg.norm(c[k] - c[(k + 1) % 4]))
        for i, c in detections.items()
        if i in ids
        for k in range(4)
    ]
    return float(np.median(sides)) if sides else None


def foot_contrast(gray: np.ndarray, feet_px: np.ndarray, radius_px: float) -> float | None:
    """The feet's median brightness over the floor's: the median of a ring 3-6 foot radii out
    from the robot's feet, away from them (grey levels); None without feet."""
    if len(feet_px) == 0:
        return None
    h, w = gray.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r = max(radius_px, 1.0)
    foot_vals, near = [], np.zeros(gray.shape, bool)
    for u, v in feet_px:
        d = np.hypot(xx - u, yy - v)
        foot_vals.append(float(np.median(gray[d <= 0.6 * r])) if (d <= 0.6 * r).any() else 0.0)
        near |= d <= 2 * r
    lo = np.clip(feet_px.min(0) - 12 * r, 0, [w - 1, h - 1]).astype(int)
    hi = np.clip(feet_px.max(0) + 12 * r, 0, [w - 1, h - 1]).astype(int)
    box = np.zeros(gray.shape, bool)
    box[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1] = True
    inner = np.zeros(gray.shape, bool)
    pad = (hi - lo) * 0.25
    a, b = (lo + pad).astype(int), (hi - pad).astype(int)
    inner[a[1] : b[1] + 1, a[0] : b[0] + 1] = True
    ring = box & ~inner & ~near
    if not ring.any():
        return None
    return float(np.median(foot_vals)) - float(np.median(gray[ring]))


def assess(tracker, poses, calib) -> list[Verdict]:
    """The verdicts on what `tracker` saw of the robot at rest (`poses`: (t, RobotOnFloor))."""
    loc = tracker.locator
    out = []
    if calib.rms_px == calib.rms_px:  # not NaN
        out.append(
            Verdict(
                "calibration",
                calib.rms_px <= MAX_CALIBRATION_PX,
                f"reprojection error {calib.rms_px:.2f} px (at most {MAX_CALIBRATION_PX:g})",
                "calibrate again with more views, held still, over the whole image",
            )
        )
    times = [t for t, _ in getattr(tracker, "_views", ())]
    if len(times) >= 2 and times[-1] > times[0]:
        fps = (len(times) - 1) / (times[-1] - times[0])
        out.append(
            Verdict(
                "frame rate",
                fps >= MIN_FPS,
                f"{fps:.1f} frames/s (at least {MIN_FPS:g})",
                "use a camera mode of 30 frames/s (MJPEG at 1280x720 on most USB webcams), or a "
                "faster machine",
            )
        )
    floor = loc.floor is not None
    ids = ", ".join(str(i) for i in loc.floor_markers.places)
    out.append(
        Verdict(
            "floor",
            floor,
            "floor markers found" if floor else f"no floor marker (ids {ids}) located",
            "lay the floor markers flat in view of the camera, at their measured places",
        )
    )
    stats = tracker.stats()
    rate = stats["located_share"]
    cards = stats.get("cards_per_frame", 0.0)
    advice = "put the robot in the middle of the view, cards up, in even light"
    if cards >= 1:  # its cards are read, and do not fix the robot as built
        advice = (
            f"its cards are read ({cards:.1f} a frame) but do not fit the robot's shape (cards "
            "on two struts, or one on a robot lying on a face as built, are needed): is a "
            "spring off, a card moved, or pair_gap_mm not the robot's?"
        )
    out.append(
        Verdict(
            "robot at rest",
            rate >= MIN_LOCATED,
            f"located in {rate:.0%} of {stats['floor_frames']} frames with the floor found "
            f"(at least {MIN_LOCATED:.0%})",
            advice,
        )
    )
    side = card_side_px(tracker.last_detections, loc.robot.ids)
    if side is None:
        out.append(
            Verdict(
                "cards",
                False,
                "no card of the robot read in the last frame",
                "move the camera closer (or use 1280x720), light the robot evenly, and check "
                "the cards face up",
            )
        )
    else:
        width = tracker.last_frame.shape[1] if tracker.last_frame is not None else 0
        better = "use 1280x720" if width < 1280 else "use a narrower lens"
        out.append(
            Verdict(
                "cards",
                side >= MIN_CARD_PX,
                f"the cards are {side:.0f} px across (at least {MIN_CARD_PX:g})",
                f"move the camera closer or {better}",
            )
        )
    frame = tracker.last_frame
    last = loc._last_robot
    if frame is not None and last is not None and floor:
        fit = last[1]
        ends = loc._struts.ends_at_feet
        depth = float(np.median((ends @ fit.R.T + fit.t)[:, 2]))
        radius = calib.K[0, 0] * loc._struts.foot_m / depth
        out.append(
            Verdict(
                "feet",
                radius >= MIN_FOOT_RADIUS_PX,
                f"a foot is {radius:.1f} px in radius (at least {MIN_FOOT_RADIUS_PX:g})",
                "move the camera closer or use 1280x720: the robot is followed by its feet "
                "while the motors run",
            )
        )
        blobs = loc.feet(frame)
        matched = loc._struts.match_feet(blobs, fit.R, fit.t) if blobs is not None else None
        gray = loc.detector.gray(frame).astype(np.float32)
        # the contrast is read where the robot's feet are, whether found as blobs or not
        cv2 = load_cv2()
        p, _ = cv2.projectPoints(
            ends, cv2.Rodrigues(fit.R)[0], fit.t.reshape(3, 1), calib.K, calib.dist
        )
        where = matched[1] if matched is not None else p.reshape(-1, 2)
        contrast = foot_contrast(gray, where, radius)
        n_feet = 0 if matched is None else len(matched[0])
        out.append(
            Verdict(
                "floor under the robot",
                contrast is not None and contrast >= MIN_FOOT_CONTRAST and n_feet >= 4,
                f"feet {contrast if contrast is not None else float('nan'):.0f} grey levels "
                f"brighter than the floor (at least {MIN_FOOT_CONTRAST:g}), {n_feet} feet "
                "followed (at least 4)",
                "put the robot on a dark matte mat: it is followed by its white feet while it "
                "moves",
            )
        )
    if len(poses) >= 2:
        xy = np.array([f.centre[:2] for _, f in poses]) * 1000
        yaw = np.unwrap([f.yaw_rad for _, f in poses])
        jitter = float(math.hypot(*xy.std(0)))
        out.append(
            Verdict(
                "jitter at rest",
                jitter <= MAX_JITTER_MM and float(yaw.std()) <= MAX_YAW_JITTER_RAD,
                f"{jitter:.2f} mm and {yaw.std():.3f} rad (sd over {len(poses)} poses; at most "
                f"{MAX_JITTER_MM:g} mm and {MAX_YAW_JITTER_RAD:g} rad)",
                "steady the camera, light the robot evenly, or move the camera closer",
            )
        )
    return out
