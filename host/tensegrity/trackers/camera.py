"""A webcam over the floor as the tracker: the robot's cards located in 3-D on every frame,
its centre projected onto the floor (vision/).

Frames come from a source (vision/sources.py) on a thread of their own, or are fed by the
simulated webcam on the simulator's clock (sim/camera.py). Each is timestamped at its
exposure's middle; the poses are kept for a few seconds, so that a trial's start and end are
the poses at the gait's start and stop (interpolated between the frames either side), not
whatever frame came last. The floor is located once from its markers, averaged over the
first frames, and held: a robot that covers a floor marker does not move the floor, and a
camera that is bumped (the held floor no longer fits its markers) is noticed and the floor
found again.

A robot not seen for longer than `max_age_s` is TrackingLost, never a distance of 0, and so is
a trial whose start or stop falls in such a gap. Each pose carries its doubt and its track
(vision/locate.py): the trial refuses a start and stop on different tracks, and after the gait
confirm() checks the track against the robot found afresh from its cards at rest, where they
can be read; refine() gives the start the yaw of the frames at rest before the gait.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import Pose, TrackingLost, wrap

FLOOR_FRAMES = 15
FLOOR_MIN_FRAMES = 5
WAIT_S = 5.0  # how long a trial waits, before it starts, for the robot to be seen
MOVED_FRAMES = 15
MOVED_PX = 3.0
CONFIRM_S = 0.5  # how long the robot is watched at rest after a gait, to confirm its track
REST_S = 0.3  # the frames before a gait that saw the robot at rest: its start yaw is theirs
#: how far a track may lie from the robot found afresh from its cards at rest (the median over
#: the frames of confirm()): a pose from the feet alone is good to about 2 mm and 0.09 rad, one
#: from the cards alone to 0.08 rad in its yaw; a track on the wrong feet is off by a third of
#: the robot's symmetry (0.5-2 rad) or by the feet's spacing
CHECK_MM = 3.0
CHECK_RAD = 0.2


class CameraTracker:
    live = True
    confirm_s = CONFIRM_S

    def __init__(
        self,
        locator,
        source=None,
        max_age_s: float = 0.5,
        clock=time.monotonic,
        advance=None,
        period_s: float = 1 / 30,
        history_s: float = 10.0,
    ) -> None:
        self.locator = locator
        self.source = source
        self.max_age_s = max_age_s
        self.clock = clock
        self.advance = advance  # fed mode: runs the simulation on to make the next frames
        self.period_s = period_s
        self._poses: deque = deque()
        self._views: deque = deque()  # (t, detections) of each frame, for confirm()
        self.history_s = history_s
        self._cond = threading.Condition()
        self._last_t: float | None = None  # the newest frame processed
        self._floor_views: list[dict[int, np.ndarray]] = []
        self._moved = 0
        self.camera_moves = 0
        self.frames = 0
        self.floor_frames = 0  # frames that came with the floor located
        self.seen = 0
        self.markers_seen = 0
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._recorder = None
        #: the recorder is written by the thread that feeds frames and opened and closed by the
        #: trial's: an FFmpeg writer used by both at once crashes the process
        self._recording = threading.Lock()
        self._reference = None  # (R, yaw) of the robot at rest before the trial
        self.last_frame = None
        self.last_detections: dict[int, np.ndarray] = {}
        #: the last confirm(): frames watched, and the gaps (mm) and turns (rad) between the
        #: track and the poses found afresh
        self.last_check: tuple[int, list[float], list[float]] | None = None
        self._thread = None
        if source is not None:
            self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
            self._thread.start()

    # frames in
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                item = self.source.read()
                if item is None:
                    raise TrackingLost(f"the camera stopped giving frames ({self.frames} read)")
                self.feed(*item)
        except BaseException as e:  # the source failed: said on the next pose()
            with self._cond:
                self._error = e
                self._cond.notify_all()

    def feed(self, t: float, frame: np.ndarray) -> None:
        """One frame, exposed around time t: detect, hold the floor, locate the robot."""
        if self.frames == 0:
            self.locator.calib.check_frame(frame)
        seen = self.locator.detect(frame)
        self._watch_floor(seen, t)
        fix = self.locator.locate(seen, t, frame)
        with self._cond:
            self.frames += 1
            self.floor_frames += self.locator.floor is not None
            self.markers_seen += sum(1 for i in seen if i in self.locator.robot.ids)
            if fix is not None:
                self.seen += 1
                self._poses.append((t, fix))
                while self._poses and self._poses[0][0] < t - self.history_s:
                    self._poses.popleft()
            self._views.append((t, seen))
            while self._views and self._views[0][0] < t - self.history_s:
                self._views.popleft()
            self._last_t = t
            self.last_frame, self.last_detections = frame, seen
            self._cond.notify_all()
        with self._recording:
            if self._recorder is not None:
                self._recorder.write(frame, seen, fix, self.locator)

    def _watch_floor(self, seen: dict[int, np.ndarray], t: float) -> None:
        loc = self.locator
        floor_ids = [i for i in loc.floor_markers.places if i in seen]
        if loc.floor is None:
            if floor_ids:
                self._floor_views.append((t, {i: seen[i] for i in floor_ids}))
            views = self._floor_views
            # FLOOR_FRAMES frames, or fewer from a slow camera once a second has passed
            if len(views) >= FLOOR_FRAMES or (
                len(views) >= FLOOR_MIN_FRAMES and views[-1][0] - views[0][0] >= 1.0
            ):
                loc.floor = _floor_from_views(loc, [v for _, v in views])
                self._floor_views = []
            return
        err = loc.floor_error_px(seen)
        self._moved = self._moved + 1 if err is not None and err > MOVED_PX else 0
        if self._moved >= MOVED_FRAMES:  # the camera was bumped: find the floor again
            loc.floor = None
            self._moved = 0
            self.camera_moves += 1

    def _wait(self, done, timeout_s: float) -> bool:
        """Until done() (asked with the lock held) or the source fails; False after timeout_s
        of frames when the simulation makes them (advance), else of the clock."""
        deadline = time.monotonic() + timeout_s
        frames0 = self.frames
        with self._cond:
            while self._error is None:
                if done():
                    return True
                if self.advance is not None:
                    if (self.frames - frames0) * self.period_s > timeout_s:
                        return False
                    self._cond.release()
                    try:
                        self.advance(self.period_s)
                    finally:
                        self._cond.acquire()
                    continue
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)
            return False

    def wait_for_floor(self, timeout_s: float = 10.0) -> None:
        """Until the floor is located (TrackingLost after timeout_s of frames without it)."""
        self._wait(lambda: self.locator.floor is not None, timeout_s)
        with self._cond:
            self._check()

    def before_trial(self) -> None:
        """Before the gait starts (the robot at rest): the floor must be known, and the robot's
        rest pose is the reference its turns are measured from."""
        self.wait_for_floor()
        self._reference = None
        if not self._wait_for_robot(self.clock() - self.period_s, WAIT_S):
            return  # said when the trial asks for its start
        with self._cond:
            fix = self._poses[-1][1]
            self._reference = (fix.R, fix.yaw_rad)

    def _wait_for_robot(self, since: float, timeout_s: float) -> bool:
        """Until the robot is located in a frame exposed after `since` (the robot was just put
        down: older frames saw it being moved, or not at all; a live camera's frames come a
        few hundred ms late); False after timeout_s of frames (or of waiting) without it."""
        return self._wait(lambda: bool(self._poses) and self._poses[-1][0] >= since, timeout_s)

    # poses out
    def _check(self) -> None:
        if self._error is not None:
            e = self._error
            if isinstance(e, TrackingLost):
                raise e
            raise TrackingLost(f"the camera failed: {e}") from e
        if self.locator.floor is None:
            ids = ", ".join(str(i) for i in self.locator.floor_markers.places)
            raise TrackingLost(
                f"the floor is not located yet: no floor marker (ids {ids}) in "
                f"{FLOOR_FRAMES} frames of {self.frames}"
            )

    def _yaw(self, fix) -> float:
        """The heading, as the ground truth measures a turn: the planar rotation (2-D Kabsch)
        of the strut ends from the robot at rest before the trial to now, plus that rest
        pose's own heading. (A robot that rolls onto another face changes its ends' plan view;
        differences of two headings each taken from the robot as built would not be the turn
        between them.)"""
        if self._reference is None:
            return fix.yaw_rad
        R0, yaw0 = self._reference
        from ..vision.locate import planar_turn

        return wrap(yaw0 + planar_turn(self.locator.robot.ends(), R0, fix.R))

    def _pose(self, t: float, fix) -> Pose:
        return Pose(
            t,
            float(fix.centre[0]) * 100,
            float(fix.centre[1]) * 100,
            self._yaw(fix),
            fix.sd_m * 100,
            fix.yaw_sd_rad,
            fix.track,
        )

    def pose(self) -> Pose:
        """The newest pose; TrackingLost if the robot has not been seen for max_age_s."""
        if self.advance is not None and self._last_t is None:
            self.advance(self.period_s)
        with self._cond:
            self._check()
            if not self._poses:
                raise TrackingLost(f"the robot not seen in {self.frames} frames")
            t, fix = self._poses[-1]
            age = self.clock() - t
            if age > self.max_age_s:
                raise TrackingLost(
                    f"the robot not seen for {age:.2f} s (neither its cards nor enough of its "
                    "feet, each matched beyond doubt)"
                )
            return self._pose(t, fix)

    def pose_at(self, t: float) -> Pose:
        """The pose at time t (a gait's start or stop): between the frames either side of it,
        once a frame after t has come; TrackingLost if the robot was not seen near t."""
        came = self._wait(
            lambda: self._last_t is not None and self._last_t >= t, self.max_age_s + 1.0
        )
        with self._cond:
            if not came and self._error is None:
                raise TrackingLost(f"no frame from the camera after t = {t:.3f} s")
            self._check()
            before = after = None
            for tp, fix in reversed(self._poses):
                if tp >= t:
                    after = (tp, fix)
                else:
                    before = (tp, fix)
                    break
            near = [p for p in (before, after) if p is not None and abs(p[0] - t) <= self.max_age_s]
            if not near:
                raise TrackingLost(
                    f"the robot not seen within {self.max_age_s:g} s of t = {t:.3f} s"
                )
            if (
                len(near) == 1
                or after[0] - before[0] > self.max_age_s
                or after[1].track != before[1].track
            ):
                tp, fix = min(near, key=lambda p: abs(p[0] - t))
                return self._pose(t, fix)
            (t0, a), (t1, b) = before, after
            w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
            x, y = (1 - w) * a.centre[:2] + w * b.centre[:2]
            ya, yb = self._yaw(a), self._yaw(b)
            return Pose(
                t,
                float(x) * 100,
                float(y) * 100,
                wrap(ya + w * wrap(yb - ya)),
                max(a.sd_m, b.sd_m) * 100,
                max(a.yaw_sd_rad, b.yaw_sd_rad),
                a.track,
            )

    def _mean_yaw(self, t_from: float, t_to: float, pose: Pose) -> Pose:
        """pose with the yaw of the frames exposed from t_from to t_to on its track, averaged
        (weighted by their doubt; a frame's error is partly shared with the next, so the
        average is taken as no surer than half the surest frame)."""
        with self._cond:
            fixes = [f for tp, f in self._poses if t_from <= tp <= t_to and f.track == pose.track]
        if not fixes:
            return pose
        yaws = np.array([self._yaw(f) for f in fixes])
        yaws = pose.yaw_rad + np.array([wrap(y - pose.yaw_rad) for y in yaws])
        sds = np.array([max(f.yaw_sd_rad, 1e-4) for f in fixes])
        w = 1 / sds**2
        mean = float((w * yaws).sum() / w.sum())
        sd = max(float(1 / math.sqrt(w.sum())), float(sds.min()) / 2)
        return replace(pose, yaw_rad=wrap(mean), yaw_sd_rad=sd)

    def refine(self, t0: float, start: Pose, t_stop: float, stop: Pose) -> tuple[Pose, Pose]:
        """The trial's start pose with the yaw of the robot at rest before the gait (the
        frames of REST_S before it started, its cards read in each); the stop pose as it was.
        After the stop the robot still turns for a moment (its spin runs down), so the frames
        after it are no measure of the yaw at the stop; the position stays the one at the
        gait's start (the robot rocks for a second after it is put down)."""
        return self._mean_yaw(t0 - REST_S, t0, start), stop

    def confirm(self, t_stop: float, stop: Pose) -> None:
        """After the gait stopped: watch the robot come to rest for CONFIRM_S, and check the
        track it was followed on against poses found afresh from its cards alone (readable
        again at rest). The track came from frame-to-frame matchings of identical feet; a
        track that took the wrong feet is self-consistent and wrong, and only a pose that owes
        nothing to it can tell. TrackingLost if the two disagree (their median over the
        frames by over CHECK_MM or CHECK_RAD), or if the robot was found afresh meanwhile. A
        robot whose cards cannot be read then (turned away) leaves the track unchecked: its
        feet were matched only where no other foot could have been taken (struts.py)."""
        self._wait(
            lambda: self._last_t is not None and self._last_t >= t_stop + CONFIRM_S,
            CONFIRM_S + 1.0,
        )
        with self._cond:
            self._check()
            window = (t_stop, t_stop + CONFIRM_S)
            track = {tp: f for tp, f in self._poses if window[0] < tp <= window[1]}
            views = [(tp, v) for tp, v in self._views if tp in track]
        for fix in track.values():
            if fix.track != stop.track:
                raise TrackingLost(
                    f"the robot at rest after the stop is not where its track put it (found "
                    f"afresh {fix.track - stop.track} time(s) within {CONFIRM_S:g} s): the "
                    "feet followed were not its own"
                )
        gaps, turns = [], []
        for tp, seen in views:
            alone = self.locator.locate_afresh(seen)
            if alone is None:
                continue
            f = track[tp]
            gaps.append(float(np.linalg.norm(alone.centre[:2] - f.centre[:2])) * 1000)
            turns.append(abs(wrap(alone.yaw_rad - f.yaw_rad)))
        self.last_check = (len(views), gaps, turns)
        if gaps and (np.median(gaps) > CHECK_MM or np.median(turns) > CHECK_RAD):
            raise TrackingLost(
                f"the robot at rest after the stop, found afresh from its cards, is "
                f"{np.median(gaps):.1f} mm and {np.median(turns):.2f} rad from where its track "
                f"put it (median of {len(gaps)} frames; at most {CHECK_MM:g} mm and "
                f"{CHECK_RAD:g} rad): the track took the wrong feet"
            )

    # what a user sees
    def stats(self) -> dict[str, float]:
        with self._cond:
            return {
                "frames": self.frames,
                "located": self.seen,
                "detection_rate": self.seen / self.frames if self.frames else 0.0,
                "floor_frames": self.floor_frames,
                "located_share": self.seen / self.floor_frames if self.floor_frames else 0.0,
                "cards_per_frame": self.markers_seen / self.frames if self.frames else 0.0,
                "camera_moves": self.camera_moves,
            }

    def recent_poses(self, seconds: float) -> list[tuple[float, object]]:
        with self._cond:
            if not self._poses:
                return []
            end = self._poses[-1][0]
            return [(t, f) for t, f in self._poses if t >= end - seconds]

    def start_recording(self, path: str | Path, fps: float | None = None) -> None:
        from ..vision.overlay import Recorder

        recorder = Recorder(path, fps or 1 / self.period_s)
        with self._recording:
            old, self._recorder = self._recorder, recorder
            if old is not None:
                old.close()

    def stop_recording(self) -> Path | None:
        with self._recording:
            rec, self._recorder = self._recorder, None
            return rec.close() if rec is not None else None

    def close(self) -> None:
        self._stop.set()
        self.stop_recording()
        if self.source is not None:
            self.source.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def _floor_from_views(locator, views: list[dict[int, np.ndarray]]):
    """The floor's pose from the mean corners of each floor marker seen in at least half of
    the views (the camera and the floor stay still while it is found)."""
    counts: dict[int, list[np.ndarray]] = {}
    for v in views:
        for i, c in v.items():
            counts.setdefault(i, []).append(c)
    mean = {i: np.mean(cs, axis=0) for i, cs in counts.items() if len(cs) >= len(views) / 2}
    return locator.fit_floor(mean)
