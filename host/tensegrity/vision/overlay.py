"""What a person sees of the tracker's work: a frame with the markers found outlined (the
robot's green, the floor's blue), the robot's centre, heading and track on the floor, and a
trial's annotated frames as a Motion-JPEG AVI (`tensegrity learn --record`, the snapshot of
`tensegrity camera check`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import VisionError, load_cv2


class Recorder:
    """Annotated frames of a trial, as a Motion-JPEG AVI beside the trial's record."""

    def __init__(self, path: str | Path, fps: float) -> None:
        self.cv2 = load_cv2()
        self.path = Path(path)
        self.fps = fps
        self.writer = None
        self.track: list[tuple[float, float, float]] = []

    def write(self, frame, seen, fix, locator) -> None:
        cv2 = self.cv2
        if self.writer is None:
            h, w = frame.shape[:2]
            self.writer = cv2.VideoWriter(
                str(self.path), cv2.VideoWriter_fourcc(*"MJPG"), self.fps, (w, h)
            )
            if not self.writer.isOpened():
                raise VisionError(f"cannot write the video {self.path}")
        if fix is not None:
            self.track.append(tuple(fix.centre))
        self.writer.write(annotate(frame, seen, fix, locator, self.track))

    def close(self) -> Path | None:
        if self.writer is None:
            return None
        self.writer.release()
        return self.path


def annotate(frame, seen, fix, locator, track=()) -> np.ndarray:
    """The frame with the markers found outlined (robot green, floor blue), the robot's centre
    and heading on the floor, and its track."""
    cv2 = load_cv2()
    out = frame.copy()
    for i, c in seen.items():
        colour = (0, 200, 0) if i in locator.robot.ids else (255, 120, 0)
        cv2.polylines(out, [c.astype(np.int32).reshape(-1, 1, 2)], True, colour, 1, cv2.LINE_AA)
        cv2.putText(
            out,
            str(i),
            tuple(int(v) for v in c[0]),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            colour,
            1,
            cv2.LINE_AA,
        )
    floor = locator.floor
    if floor is not None:

        def project(points_floor):
            rvec = cv2.Rodrigues(floor.R)[0]
            p, _ = cv2.projectPoints(
                np.asarray(points_floor, float).reshape(-1, 3),
                rvec,
                floor.t.reshape(3, 1),
                locator.calib.K,
                locator.calib.dist,
            )
            return p.reshape(-1, 2)

        if len(track) > 1:
            pts = project([(x, y, 0.0) for x, y, _ in track])
            cv2.polylines(
                out, [pts.astype(np.int32).reshape(-1, 1, 2)], False, (0, 220, 255), 1, cv2.LINE_AA
            )
        if fix is not None:
            c = fix.centre
            head = (c[0] + 0.03 * math.cos(fix.yaw_rad), c[1] + 0.03 * math.sin(fix.yaw_rad), 0)
            p = project([(c[0], c[1], 0.0), head])
            cv2.circle(out, tuple(int(v) for v in p[0]), 4, (0, 0, 255), -1, cv2.LINE_AA)
            cv2.line(
                out,
                tuple(int(v) for v in p[0]),
                tuple(int(v) for v in p[1]),
                (0, 0, 255),
                1,
                cv2.LINE_AA,
            )
            cv2.putText(
                out,
                f"x {c[0] * 100:.1f} y {c[1] * 100:.1f} cm yaw {fix.yaw_rad:.2f}",
                (8, 18),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.5,
                (0, 0, 255),
                1,
                cv2.LINE_AA,
            )
    if fix is None:
        cv2.putText(
            out,
            "robot not seen",
            (8, 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 0, 255),
            1,
            cv2.LINE_AA,
        )
    return out
