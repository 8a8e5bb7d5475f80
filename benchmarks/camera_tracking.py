"""The camera tracker against the simulator's ground truth, on the simulated webcam.

    python benchmarks/camera_tracking.py [--part accuracy|amplitude|covered|speed|learning|all]
                                         [--gaits 30] [--runs 5] [--trials 15] [--seed 0]

Every frame is rendered by MuJoCo (sim/camera.py: 1280x720 at 30 fps, a 16-ms exposure of 4
sub-frames, lens distortion, shot and read noise, uneven light, JPEG), and the tracker uses
its own calibration from rendered views of the ChArUco board and the cards as measured on the
robot, never the simulator's truth. Printed, each with PASS or MISS against its target:
- accuracy: `--gaits` random gaits through the trial runner (the yaw rule on): distance error
  per trial (camera start-to-stop against the strut ends' centroid), yaw error, the share of
  trials measured, the calibration's reprojection error;
- amplitude: detection at the paper's strut-end amplitude (2.3 cm): the motors' eccentric
  moment scaled until the simulated amplitude is the paper's, then frames located;
- covered: the robot covered by a sheet for part of a trial: TrackingLost, never a pose;
- speed: frames per second of the tracker's work per frame (detection, feet, fit) on one
  core, at 640x480 and 1280x720, as a ratio against OpenCV's bare detectMarkers on the same
  frames;
- learning: `--runs` runs of `--trials` trials measured by the camera and by the ground
  truth, same seeds; each run's best gait re-run on the ground truth (5 fresh placements).
Rendering on a software GL (llvmpipe) costs about 0.15 s a frame: `--part accuracy` with 30
gaits takes about 10 minutes on two cores, `--part learning` with 5 x 15 about 25.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

TRIAL_S = 3.0


def verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def accuracy(n_gaits: int, seed: int) -> None:
    from tensegrity.rigs import CameraSimTrials
    from tensegrity.sim.geometry import planar_yaw
    from tensegrity.trackers import wrap
    from tensegrity.trial import TrialError

    t0 = time.perf_counter()
    rig = CameraSimTrials("intact", seed)
    calib = rig.calibration
    print(
        f"calibration: {calib.views} views, reprojection error {calib.rms_px:.3f} px "
        f"(target <= 0.5) {verdict(calib.rms_px <= 0.5)}"
    )
    truth_K = rig.spec.calibration().K
    print(
        f"  focal length {calib.K[0, 0]:.1f} px (true {truth_K[0, 0]:.1f}), "
        f"k1 {calib.dist[0]:+.3f} (true {rig.spec.distortion[0]:+.3f})"
    )
    rng = np.random.default_rng(seed)
    errors, yaw_errors, truths, failed = [], [], [], 0
    for attempt in range(n_gaits):
        x = rng.uniform(0, 1, 3)
        try:
            result = rig.run(x, attempt)
        except TrialError as e:
            failed += 1
            print(f"  gait {attempt}: {e}")
            continue
        d = rig.driver
        a, b = d.ends_at_start, d.ends_at_stop
        true_cm = float(np.linalg.norm((b[:, :2].mean(0) - a[:, :2].mean(0)) * 100))
        p0, p1 = rig.tracker.pose_at(d.t_start), rig.tracker.pose_at(d.t_stop)
        true_yaw = planar_yaw(a, b)
        errors.append((result.distance_cm - true_cm) * 10)
        yaw_errors.append(wrap(wrap(p1.yaw_rad - p0.yaw_rad) - true_yaw))
        truths.append(true_cm)
    stats = rig.tracker.stats()
    rig.close()
    e = np.abs(errors)
    ye = np.abs(yaw_errors)
    print(
        f"{len(errors)} of {n_gaits} trials measured ({failed} TrackingLost), true distances "
        f"{min(truths):.1f}-{max(truths):.1f} cm, frames located {stats['detection_rate']:.1%}"
        f" of {stats['frames']}"
    )
    print(
        f"distance error per trial: median {np.median(e):.2f} mm (target <= 2) "
        f"{verdict(np.median(e) <= 2)}, 90th percentile {np.percentile(e, 90):.2f} mm "
        f"(target <= 5) {verdict(np.percentile(e, 90) <= 5)}, worst {e.max():.2f} mm, "
        f"mean signed {np.mean(errors):+.2f} mm"
    )
    print(
        f"yaw error: median {np.median(ye):.4f} rad (target <= 0.02) "
        f"{verdict(np.median(ye) <= 0.02)}, 90th percentile {np.percentile(ye, 90):.4f} rad"
    )
    print(
        f"measured share {len(errors) / n_gaits:.0%} {verdict(failed == 0)}; "
        f"{time.perf_counter() - t0:.0f} s"
    )


def amplitude(n_gaits: int, seed: int) -> None:
    from tensegrity.rigs import CameraSimTrials
    from tensegrity.sim.models import DEFAULT_MODEL, default_params
    from tensegrity.sim.robot import SimRobot
    from tensegrity.trial import TrialError

    base = default_params(DEFAULT_MODEL)
    rng = np.random.default_rng(seed + 1)
    gaits = rng.uniform(0, 1, (6, 3))
    chosen = None
    # the simulated amplitude saturates near 1.8 cm (the robot hops): the largest it gives
    for k in (1.0, 6.0, 16.0, 25.0):
        params = base.with_(eccentric_moment_g_mm=base.eccentric_moment_g_mm * k)
        robot = SimRobot("intact", params, seed)
        amps = [robot.trial(x, i).marker_z_amplitude_cm for i, x in enumerate(gaits)]
        amp = float(np.median(amps))
        print(f"  eccentric moment x{k:g}: strut-end amplitude {amp:.2f} cm")
        if chosen is None or abs(amp - 2.3) < abs(chosen[1] - 2.3):
            chosen = (k, amp, params)
    k, amp, params = chosen
    rig = CameraSimTrials("intact", seed, params=params)
    lost = 0
    for attempt in range(n_gaits):
        try:
            rig.run(rng.uniform(0, 1, 3), attempt)
        except TrialError:
            lost += 1
    s = rig.tracker.stats()
    rig.close()
    print(
        f"at amplitude {amp:.2f} cm (paper 2.3; moment x{k:g}): frames located "
        f"{s['detection_rate']:.1%} of {s['frames']} (target >= 95%) "
        f"{verdict(s['detection_rate'] >= 0.95)}, {lost} of {n_gaits} trials lost, "
        f"{s['cards_per_frame']:.2f} cards a frame"
    )


def covered(seed: int) -> None:
    from tensegrity.rigs import CameraSimTrials
    from tensegrity.trackers import TrackingLost

    rig = CameraSimTrials("intact", seed)
    feed = rig.tracker.feed
    cover = {"on": False}

    def sheet(t, frame):  # a sheet of paper held over the robot
        if cover["on"]:
            frame = frame.copy()
            h, w = frame.shape[:2]
            frame[h // 2 - 150 : h // 2 + 150, w // 2 - 150 : w // 2 + 150] = (200, 200, 195)
        feed(t, frame)

    rig.driver.sink = sheet
    rig.driver.reset_for_trial(0)
    rig.tracker.before_trial()
    seen_before = rig.tracker.pose()
    cover["on"] = True
    rig.driver.hold(1.0)
    outcome = []
    try:
        p = rig.tracker.pose()
        outcome.append(f"a pose {p}")
    except TrackingLost as e:
        outcome.append(f"TrackingLost ({e})")
    try:
        p = rig.tracker.pose_at(rig.driver.now())
        outcome.append(f"a pose {p}")
    except TrackingLost as e:
        outcome.append(f"TrackingLost ({e})")
    cover["on"] = False
    rig.driver.hold(1.0)
    after = rig.tracker.pose()
    rig.close()
    ok = all(o.startswith("TrackingLost") for o in outcome)
    print(f"covered robot: pose() gave {outcome[0]}; pose_at(now) gave {outcome[1]} {verdict(ok)}")
    moved = np.hypot(after.x_cm - seen_before.x_cm, after.y_cm - seen_before.y_cm) * 10
    print(f"  uncovered again: located {moved:.2f} mm from where it was (at rest)")


def speed(seed: int, n_frames: int = 60) -> None:
    import cv2
    from tensegrity.sim.camera import SimCamera, SimCameraDriver, WebcamSpec
    from tensegrity.sim.robot import SimRobot
    from tensegrity.sim.scene import Scene, measured_markers
    from tensegrity.trackers.camera import CameraTracker
    from tensegrity.vision import dictionary
    from tensegrity.vision.locate import Locator
    from tensegrity.vision.markers import FloorMarkers

    cv2.setNumThreads(1)
    for w, h in ((640, 480), (1280, 720)):
        robot = SimRobot("intact", seed=seed)
        markers = measured_markers(robot)
        spec = WebcamSpec(width=w, height=h, seed=seed)
        camera = SimCamera(robot, spec, Scene(robot_markers=markers))
        frames = []
        driver = SimCameraDriver(
            robot, camera, sink=lambda t, f, frames=frames: frames.append((t, f))
        )
        driver.reset_for_trial(0)
        driver.set_speeds(np.array([0.9, 0.2, 0.8]))
        driver.hold(n_frames / spec.fps)
        camera.close()
        bare = cv2.aruco.ArucoDetector(dictionary(), cv2.aruco.DetectorParameters())
        grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for _, f in frames]
        t = time.perf_counter()
        for g in grays:
            bare.detectMarkers(g)
        bare_s = (time.perf_counter() - t) / len(grays)
        tracker = CameraTracker(
            Locator(spec.calibration(), markers, FloorMarkers()),
            clock=lambda frames=frames: frames[-1][0],
        )
        t = time.perf_counter()
        for tf, f in frames:
            tracker.feed(tf, f)
        ours_s = (time.perf_counter() - t) / len(frames)
        s = tracker.stats()
        print(
            f"speed at {w}x{h}, one core: tracker {1 / ours_s:.0f} frames/s "
            f"({ours_s * 1000:.1f} ms a frame; target >= 60 {verdict(1 / ours_s >= 60)}), "
            f"bare detectMarkers {1 / bare_s:.0f} frames/s: ratio {ours_s / bare_s:.2f}; "
            f"located {s['detection_rate']:.0%} of {s['frames']}"
        )


def learning(runs: int, trials: int, seed: int) -> None:
    from tensegrity.rigs import CameraSimTrials, SimTrials
    from tensegrity.run import LearningRun, RunSettings
    from tensegrity.sim.robot import SimRobot

    def true_speed(x, s):
        robot = SimRobot("intact", seed=10_000 + s)
        return float(np.mean([robot.trial(np.array(x), k).result.speed_cm_s for k in range(5)]))

    found = {"camera": [], "truth": []}
    lost = 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(runs):
            for name in ("camera", "truth"):
                s = seed + r
                source = (
                    CameraSimTrials("intact", s) if name == "camera" else SimTrials("intact", s)
                )
                settings = RunSettings(
                    robot="sim:intact", algorithm="bo-prior", profile="paper", trials=trials, seed=s
                )
                run = LearningRun.start(f"{tmp}/{name}{r}", settings, source=source)
                run.run()
                lost += sum(1 for rec in run.journal.records if rec.status == "failed")
                x, best = run.best()
                run.close()
                found[name].append(true_speed(x, s))
                print(
                    f"  run {r} {name}: best trial {best:.2f} cm/s, true speed of its gait "
                    f"{found[name][-1]:.2f} cm/s"
                )
    c, t = np.mean(found["camera"]), np.mean(found["truth"])
    print(
        f"learning {runs} x {trials} trials: gaits found with the camera go {c:.2f} cm/s, "
        f"with the ground truth {t:.2f} cm/s: {c / t:.0%} (target >= 90%) "
        f"{verdict(c >= 0.9 * t)}; {lost} camera trials lost"
    )


#: the setups a user's table may differ in, each beside the default in one run: the rig's
#: keyword arguments, the webcam's changes, and the gaits (uniform, or fast: every motor near
#: full, the gaits learning looks for); "cover" holds a hand over the robot for a second
CONDITIONS = {
    "default": {},
    "light floor": {"rig": {"floor_rgb": (0.82, 0.80, 0.74)}},
    "wooden floor": {"rig": {"floor_rgb": (0.62, 0.45, 0.28)}},
    "fast gaits": {"fast": True},
    "damaged robot": {"rig": {"variant": "damaged"}},
    "15 fps": {"spec": {"fps": 15.0}},
    "5 fps": {"spec": {"fps": 5.0}},  # what sim board --camera renders on a software GL
    "33 ms exposure": {"spec": {"exposure_s": 0.033}},
    "JPEG 35": {"spec": {"jpeg_quality": 35}},
    "640x480": {"spec": {"width": 640, "height": 480}},
    "1.3 m up": {"spec": {"height_m": 1.3}},
    "wide lens": {"spec": {"fovy_deg": 75.0}},
    "hand over it": {"cover": True},
}
WRONG_MM, WRONG_RAD = 5.0, 0.05


def one_condition(name: str, n_gaits: int, seed: int) -> dict:
    """n_gaits trials of one condition: measured, refused (with why) and wrong, and the errors
    of those measured."""
    from tensegrity.rigs import CameraSimTrials
    from tensegrity.sim.camera import WebcamSpec
    from tensegrity.sim.geometry import planar_yaw
    from tensegrity.trackers import wrap
    from tensegrity.trial import TrialError

    c = CONDITIONS[name]
    kw = dict(c.get("rig", {}))
    variant = kw.pop("variant", "intact")
    spec = WebcamSpec(seed=seed).with_(**c.get("spec", {}))
    try:
        rig = CameraSimTrials(variant, seed, spec=spec, **kw)
    except Exception as e:  # noqa: BLE001 - a setup that cannot even calibrate is said
        return {"name": name, "setup": f"{type(e).__name__}: {e}"}
    # what `camera check` says of the setup, the robot at rest for a second first
    from tensegrity.vision.checks import assess

    rig.driver.reset_for_trial(10_000)
    rig.driver.hold(1.0)
    verdicts = assess(rig.tracker, rig.tracker.recent_poses(1.0), rig.calibration)
    check = [v.name for v in verdicts if not v.ok]
    rng = np.random.default_rng(seed)
    feed = rig.tracker.feed
    if c.get("cover"):

        def hand(t, frame):  # a hand held over the robot from 1.0 to 2.0 s into each gait
            d = rig.driver
            if d.ends_at_start is not None and d.t_start + 1.0 <= t <= d.t_start + 2.0:
                h, w = frame.shape[:2]
                frame = frame.copy()
                frame[h // 2 - 40 : h // 2 + 140, w // 2 - 200 : w // 2 + 60] = (60, 90, 150)
            feed(t, frame)

        rig.driver.sink = hand
    out = {"name": name, "measured": 0, "refused": [], "wrong": 0, "dist": [], "yaw": []}
    out["check"] = check
    for attempt in range(n_gaits):
        x = rng.uniform(0.8, 1.0, 3) if c.get("fast") else rng.uniform(0, 1, 3)
        rig.driver.ends_at_start = None
        try:
            result = rig.run(x, attempt)
        except TrialError as e:
            out["refused"].append(str(e))
            continue
        d = rig.driver
        a, b = d.ends_at_start, d.ends_at_stop
        true_cm = float(np.linalg.norm((b[:, :2].mean(0) - a[:, :2].mean(0)) * 100))
        turn = result.turn_rad  # the trial's own measure of its turn
        if turn is None:
            p0, p1 = rig.tracker.pose_at(d.t_start), rig.tracker.pose_at(d.t_stop)
            turn = wrap(p1.yaw_rad - p0.yaw_rad)
        de = abs(result.distance_cm - true_cm) * 10
        ye = abs(wrap(turn - planar_yaw(a, b)))
        out["measured"] += 1
        out["dist"].append(de)
        out["yaw"].append(ye)
        if de > WRONG_MM or ye > WRONG_RAD:
            out["wrong"] += 1
            out.setdefault("wrongs", []).append(f"{de:.1f} mm, {ye:.3f} rad")
    rig.close()
    return out


def conditions(n_gaits: int, seed: int, names=None) -> None:
    """Every condition at n_gaits gaits, two at a time (a process each: MuJoCo's GL context
    and OpenCV are per process)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    names = names or list(CONDITIONS)
    print(
        f"{'condition':16s} measured refused wrong  dist median/p90 mm  yaw median rad  "
        f"(wrong: > {WRONG_MM:g} mm or > {WRONG_RAD:g} rad)",
        flush=True,
    )
    with ProcessPoolExecutor(max_workers=2) as pool:
        for future in as_completed([pool.submit(one_condition, n, n_gaits, seed) for n in names]):
            print_condition(future.result())


def print_condition(r: dict) -> None:
    if "setup" in r:
        print(f"{r['name']:16s} refused at setup: {r['setup']}", flush=True)
        return
    n = r["measured"] + len(r["refused"])
    dist = np.array(r["dist"]) if r["dist"] else np.array([np.nan])
    yaw = np.array(r["yaw"]) if r["yaw"] else np.array([np.nan])
    # a setup `camera check` fails need not be measured, but must not be measured wrong
    ok = r["wrong"] == 0 and (r["measured"] >= 0.9 * n or bool(r["check"]))
    check = "check FAILS: " + ", ".join(r["check"]) if r["check"] else "check passes"
    print(
        f"{r['name']:16s} {r['measured']:3d}/{n:<3d}  {len(r['refused']):3d}    "
        f"{r['wrong']:3d}    {np.median(dist):5.2f} / {np.percentile(dist, 90):5.2f}"
        f"        {np.median(yaw):.4f}        {verdict(ok)}  ({check})"
    )
    for w in r.get("wrongs", []):
        print(f"{'':20s}wrong: {w}")
    reasons: dict[str, int] = {}
    for e in r["refused"]:
        key = e.split(": ", 1)[1][:70] if ": " in e else e[:70]
        reasons[key] = reasons.get(key, 0) + 1
    for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]):
        print(f"{'':20s}refused {v}x: {k}")
    sys.stdout.flush()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--part",
        default="all",
        choices=["accuracy", "amplitude", "covered", "speed", "learning", "all"],
    )
    ap.add_argument(
        "--conditions",
        nargs="*",
        metavar="NAME",
        help="the matrix of setups instead (all, or those named: "
        + ", ".join(repr(n) for n in CONDITIONS)
        + "); --gaits each",
    )
    ap.add_argument("--gaits", type=int, default=30)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--trials", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.conditions is not None:
        unknown = [n for n in a.conditions if n not in CONDITIONS]
        if unknown:
            ap.error(f"unknown condition(s) {unknown}; known: {list(CONDITIONS)}")
        t = time.perf_counter()
        print(f"== conditions, {a.gaits} gaits each", flush=True)
        conditions(a.gaits, a.seed, a.conditions or None)
        print(f"  ({time.perf_counter() - t:.0f} s)", flush=True)
        return 0
    parts = (
        [a.part] if a.part != "all" else ["speed", "covered", "accuracy", "amplitude", "learning"]
    )
    for part in parts:
        t = time.perf_counter()
        print(f"== {part}", flush=True)
        if part == "accuracy":
            accuracy(a.gaits, a.seed)
        elif part == "amplitude":
            amplitude(max(5, a.gaits // 3), a.seed)
        elif part == "covered":
            covered(a.seed)
        elif part == "speed":
            speed(a.seed)
        else:
            learning(a.runs, a.trials, a.seed)
        print(f"  ({time.perf_counter() - t:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
