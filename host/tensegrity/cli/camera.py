"""tensegrity camera: the webcam tracker's setup. Print the markers, calibrate the camera, check
the tracker at rest, or make the same files from the simulated webcam to try it all first."""

from __future__ import annotations

import argparse
import errno
import os
from pathlib import Path

from .. import TensegrityError
from .args import Parser, int_at_least, path_arg, seconds_at_most, writable_file, writing
from .output import say


def _positive_px(text: str) -> float:
    text = text.strip()
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--max-rms must be a number, got {text!r}") from None
    if not 0 < value < 100:  # NaN fails this too
        raise argparse.ArgumentTypeError(
            f"--max-rms must be a reprojection error in pixels, above 0 and below 100 (1.0: a "
            f"good calibration is 0.2-0.5), got {text}"
        )
    return value


def add_parser(sub) -> None:
    cam = sub.add_parser(
        "camera", help="the webcam tracker: print markers, calibrate, check (docs/hardware.md)"
    )
    csub = cam.add_subparsers(
        dest="camera_command", required=True, parser_class=Parser, metavar="CAMERACOMMAND"
    )
    markers = csub.add_parser(
        "markers",
        help="the robot's cards, the floor markers and the calibration board at printed size",
    )
    markers.add_argument("--out", type=path_arg, required=True, metavar="FILE.pdf")
    markers.add_argument(
        "--config",
        type=path_arg,
        metavar="RIG.toml",
        help="the floor markers and card sizes of this rig's [tracker]",
    )
    cal = csub.add_parser(
        "calibrate", help="the camera's intrinsics and distortion from views of the board"
    )
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", type=path_arg, metavar="DIR", help="a folder of board views")
    src.add_argument(
        "--device",
        metavar="DEV",
        help="a camera (0, /dev/video0, http://...) to collect views from",
    )
    cal.add_argument(
        "--views",
        type=int_at_least(8, "--views", 200),
        default=25,
        help="views to collect from --device (default 25)",
    )
    cal.add_argument("--width", type=int_at_least(16, "--width", 8192), default=1280)
    cal.add_argument("--height", type=int_at_least(16, "--height", 8192), default=720)
    cal.add_argument(
        "--max-rms",
        type=_positive_px,
        default=1.0,
        metavar="PX",
        help="refuse a calibration whose reprojection error is above PX (1.0)",
    )
    cal.add_argument("--out", type=path_arg, default=Path("camera.json"), metavar="FILE.json")
    check = csub.add_parser(
        "check",
        help="detection rate, frame rate and pose jitter of the robot at rest; a snapshot PNG",
    )
    check.add_argument(
        "--config",
        type=path_arg,
        required=True,
        metavar="RIG.toml",
        help='a rig whose [tracker] kind is "camera"',
    )
    check.add_argument("--seconds", type=seconds_at_most("--seconds", 600), default=5.0)
    check.add_argument(
        "--snapshot", type=path_arg, default=Path("camera-check.png"), metavar="FILE.png"
    )
    simulate = csub.add_parser(
        "simulate",
        help="the simulated webcam's board views and a video of the robot, to try the rest on",
    )
    simulate.add_argument("--out", type=path_arg, required=True, metavar="DIR")
    simulate.add_argument("--views", type=int_at_least(8, "--views", 200), default=24)
    simulate.add_argument(
        "--seconds",
        type=seconds_at_most("--seconds", 60),
        default=3.0,
        help="of the robot at rest (default 3)",
    )
    simulate.add_argument("--seed", type=int_at_least(0, "--seed", 2**32 - 1), default=0)
    cam.set_defaults(run=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    return {"markers": _markers, "calibrate": _calibrate, "check": _check, "simulate": _simulate}[
        args.camera_command
    ](args)


def _setup(config: Path):
    from ..config import load
    from ..rigs import camera_setup

    return _camera_tracker(load(config), config), camera_setup(load(config)["tracker"], config)


def _camera_tracker(cfg: dict, config: Path) -> dict:
    """The rig's [tracker] table, which must be a camera's."""
    from ..config import ConfigError

    tracker = cfg["tracker"]
    if tracker.get("kind") != "camera":
        if tracker == {"kind": "manual"} and not _has_tracker_table(config):
            found = "has no [tracker] table"
        else:
            found = f"has [tracker] kind = {tracker.get('kind')!r}"
        raise ConfigError(
            f'{config} {found}; a webcam rig needs [tracker] kind = "camera" with its device '
            'and calibration (docs/hardware.md, "A webcam as the tracker")'
        )
    return tracker


def _has_tracker_table(config: Path) -> bool:
    import tomllib

    from ..config import toml_text

    return "tracker" in tomllib.loads(toml_text(Path(config).read_bytes(), config))


def _markers(args) -> int:
    from ..vision.markers import FloorMarkers, RobotMarkers, mass_g, write_sheet

    robot, floor = RobotMarkers(), FloorMarkers()
    if args.config is not None:
        from ..config import load

        tracker = _camera_tracker(load(args.config), args.config)
        kw = {k: float(tracker[k]) for k in ("pair_gap_mm", "marker_mm", "lift_mm") if k in tracker}
        if "marker_mm" in kw:
            kw["card_mm"] = kw["marker_mm"] + 2
        robot = RobotMarkers(**kw)
        if "floor" in tracker:
            floor = FloorMarkers(
                {int(k): (float(v[0]), float(v[1])) for k, v in tracker["floor"].items()},
                float(tracker.get("floor_marker_mm", 60.0)),
            )
    writable_file(args.out, "--out")
    with writing("the marker sheet", args.out):
        paths = write_sheet(args.out, robot, floor)
    say(
        f"wrote {', '.join(map(str, paths))}: {len(robot.ids)} robot cards "
        f"({robot.marker_mm:g} mm, about "
        f"{mass_g(robot):.1f} g with their posts' glue), {len(floor.places)} floor markers "
        f"({floor.marker_mm:g} mm), the calibration board; print at 100% and measure the ruler"
    )
    return 0


def _calibrate(args) -> int:
    from ..vision import VisionError
    from ..vision.calibration import calibrate
    from ..vision.sources import FolderSource, open_source

    writable_file(args.out, "--out")  # before the views are collected, not after
    if args.images is not None:
        if not args.images.is_dir():
            raise VisionError(f"--images {args.images}: no such folder")
        source = FolderSource(args.images)
        frames = []
        while (item := source.read()) is not None:
            frames.append(item[1])
    else:
        frames = _collect_views(open_source(args.device, args.width, args.height, 30), args.views)
    calib = calibrate(frames, max_rms_px=args.max_rms)
    with writing("the calibration", args.out):
        calib.save(args.out)
    w, h = calib.size
    say(
        f"{args.out}: {w}x{h}, {calib.views} views, reprojection error {calib.rms_px:.3f} px, "
        f"corners over {calib.coverage:.0%} of the image; focal length {calib.K[0, 0]:.1f} px, "
        f"k1 {calib.dist[0]:+.3f}"
    )
    return 0


def _collect_views(source, n: int, spacing_s: float = 0.7) -> list:
    """n frames showing the board, at least spacing_s apart (move the board between them)."""
    import cv2

    from ..vision.markers import CharucoSpec

    detector = cv2.aruco.CharucoDetector(CharucoSpec().board())
    views, last = [], None
    say(f"show the board to the camera, tilted, in every part of the image: {n} views")
    try:
        while len(views) < n:
            item = source.read()
            if item is None:
                break
            t, frame = item
            if last is not None and t - last < spacing_s:
                continue
            corners, ids, _, _ = detector.detectBoard(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
            if ids is not None and len(ids) >= 8:
                views.append(frame)
                last = t
                say(f"  view {len(views)}/{n}: {len(ids)} corners")
    finally:
        source.close()
    return views


def _check(args) -> int:
    import time

    import cv2
    import numpy as np

    from ..trackers import TrackingLost
    from ..trackers.camera import CameraTracker
    from ..vision.locate import Locator
    from ..vision.overlay import annotate
    from ..vision.sources import open_source

    _check_snapshot(args.snapshot)
    tracker_cfg, (calib, markers, floor) = _setup(args.config)
    source = open_source(
        tracker_cfg["device"],
        calib.size[0],
        calib.size[1],
        tracker_cfg.get("fps", 30),
        tracker_cfg.get("latency_s", 0.03),
    )
    locator = Locator(calib, markers, floor)
    if getattr(source, "live", True):
        tracker = CameraTracker(locator, source, max_age_s=tracker_cfg.get("max_age_s", 0.5))
        time.sleep(args.seconds)
        tracker._stop.set()
    else:  # a video file: every frame, as fast as it decodes
        tracker = CameraTracker(locator, max_age_s=tracker_cfg.get("max_age_s", 0.5))
        t_first = None
        while (item := source.read()) is not None:
            t, frame = item
            t_first = t if t_first is None else t_first
            if t - t_first > args.seconds:
                break
            tracker.feed(t, frame)
        source.close()
    stats = tracker.stats()
    poses = tracker.recent_poses(args.seconds + 1)
    frame = tracker.last_frame
    if frame is None:
        raise TrackingLost(f"no frame from the camera {tracker_cfg['device']!r}")
    fix = poses[-1][1] if poses else None
    picture = annotate(frame, tracker.last_detections, fix, locator)
    with writing("the snapshot", args.snapshot):
        if not cv2.imwrite(str(args.snapshot), picture):
            raise OSError(f"OpenCV wrote nothing to {args.snapshot}")
    ts = [t for t, _ in poses]
    rate = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0
    say(
        f"{stats['frames']} frames, robot located in {stats['detection_rate']:.0%} "
        f"({stats['cards_per_frame']:.1f} cards a frame), {rate:.1f} located frames/s; "
        f"floor {'found' if locator.floor is not None else 'NOT found'}"
    )
    if len(poses) >= 2:
        xy = np.array([f.centre[:2] for _, f in poses]) * 1000
        yaw = np.unwrap([f.yaw_rad for _, f in poses]) * 1000
        say(
            f"at rest: jitter {xy[:, 0].std():.2f} x {xy[:, 1].std():.2f} mm, yaw "
            f"{yaw.std():.2f} mrad (sd over {len(poses)} poses); the robot at "
            f"({xy[-1, 0] / 10:.1f}, {xy[-1, 1] / 10:.1f}) cm"
        )
    say(f"snapshot: {args.snapshot}")
    from ..vision.checks import assess

    verdicts = assess(tracker, poses, calib)
    for v in verdicts:
        say(v.line())
    tracker.close()
    failed = [v.name for v in verdicts if not v.ok]
    if failed:
        say(f"this setup would measure trials wrong or refuse them: {', '.join(failed)}")
        return 1
    say("the setup passes: trials can be measured")
    return 0


def _check_snapshot(path: Path) -> None:
    """--snapshot: a picture file OpenCV can write, in a folder that can be written."""
    from ..vision import VisionError, load_cv2

    if not load_cv2().haveImageWriter(str(path)):
        raise VisionError(
            f"--snapshot {path}: OpenCV writes no picture of type {path.suffix or '(none)'!r}; "
            "give a .png (or .jpg) file"
        )
    writable_file(path, "--snapshot")


def _simulate(args) -> int:
    import cv2

    from ..sim.camera import SimCamera, SimCameraDriver, WebcamSpec
    from ..sim.robot import SimRobot
    from ..sim.scene import Scene, measured_markers

    out = args.out
    if out.exists() and not out.is_dir():
        raise TensegrityError(f"--out {out} is a file; give a folder (it is made if need be)")
    with writing("the folder", out):
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, "permission denied", str(out))
    robot = SimRobot("intact", seed=args.seed)
    markers = measured_markers(robot)
    spec = WebcamSpec(seed=args.seed)
    camera = SimCamera(robot, spec, Scene(robot_markers=markers))
    views = out / "views"
    views.mkdir(exist_ok=True)
    for k, frame in enumerate(camera.board_views(args.views, seed=args.seed)):
        cv2.imwrite(str(views / f"view-{k:03d}.png"), frame)
    writer = cv2.VideoWriter(
        str(out / "robot.avi"), cv2.VideoWriter_fourcc(*"MJPG"), spec.fps, (spec.width, spec.height)
    )
    driver = SimCameraDriver(robot, camera, sink=lambda t, f: writer.write(f))
    driver.reset_for_trial(0)
    driver.hold(args.seconds)
    writer.release()
    camera.close()
    toml = out / "camera.toml"
    toml.write_text(
        "# the simulated webcam's rig: tensegrity camera calibrate --images views, then check\n"
        '[robot]\nkind = "strut"\nport = "socket://127.0.0.1:7777"\n\n'
        '[tracker]\nkind = "camera"\ndevice = "robot.avi"\ncalibration = "camera.json"\n'
        f"pair_gap_mm = {markers.pair_gap_mm:g}\n"
    )
    say(
        f"wrote {views}/ ({args.views} board views), {out / 'robot.avi'} ({args.seconds:g} s of "
        f"the robot at rest) and {toml}; then:\n"
        f"  tensegrity camera calibrate --images {views} --out {out / 'camera.json'}\n"
        f"  cd {out} && tensegrity camera check --config camera.toml"
    )
    return 0
