"""The camera tracker: markers, calibration, the fit, the sources, the commands, on frames the
simulated webcam renders (MuJoCo, offscreen: `render` tests), and the MPU-6050's low-pass."""

import http.server
import json
import math
import os
import socketserver
import subprocess
import sys
import threading

import cv2  # the test extra installs opencv-python-headless: a missing one fails here
import numpy as np
import pytest
from tensegrity.vision import VisionError
from tensegrity.vision import calibration as calibration_mod
from tensegrity.vision.markers import (
    CharucoSpec,
    FloorMarkers,
    RobotMarkers,
    check_ids,
    write_sheet,
)

from tests.timing import scaled

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
ENV.setdefault("MUJOCO_GL", "egl")


def cli(*args, cwd=None, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "tensegrity", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout,
        cwd=cwd,
    )


# the marker set
def test_cards_are_squares_of_their_size_facing_out_of_the_robot():
    m = RobotMarkers()
    corners = m.corners()
    assert sorted(corners) == list(range(12))
    for (centre, u, v, n), c in zip(m.frames(), corners.values(), strict=True):
        sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
        assert np.allclose(sides, m.marker_mm / 1000)
        assert np.allclose(np.cross(u, v), n)  # printed side out, right-handed
        assert centre @ n > 0  # out of the robot
        assert abs(np.dot(u, n)) < 1e-12
    # two cards a strut, 20 mm either side of its middle, on 15-mm posts
    ends = m.ends()
    mid0 = (ends[0] + ends[1]) / 2
    c0, c1 = m.frames()[0][0], m.frames()[1][0]
    assert np.linalg.norm(c1 - c0) == pytest.approx(2 * m.spread_mm / 1000)
    assert np.linalg.norm((c0 + c1) / 2 - mid0) == pytest.approx(m.lift_mm / 1000)


def test_the_measured_gap_sets_the_struts_and_the_resting_height():
    wide, tight = RobotMarkers(), RobotMarkers(pair_gap_mm=41.4)
    e = tight.ends()
    assert np.linalg.norm((e[0] + e[1]) / 2 - (e[2] + e[3]) / 2) == pytest.approx(0.0414)
    assert np.allclose(np.linalg.norm(e[0::2] - e[1::2], axis=1), 0.094)
    # (a + b) / sqrt 3 above a spring triangle, and the feet
    assert tight.rest_height_m() == pytest.approx((0.0207 + 0.047) / math.sqrt(3) + 0.004)
    assert wide.rest_height_m() > tight.rest_height_m()
    assert RobotMarkers().face_normals().shape == (20, 3)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"ids": (0, 1, 2)}, "two cards per strut"),
        ({"ids": tuple(range(11)) + (0,)}, "distinct ids"),
        ({"marker_mm": 30.0, "card_mm": 22.0}, "fit its card"),
        ({"pair_gap_mm": 5.0}, "no gap between parallel struts"),
    ],
)
def test_a_marker_set_that_cannot_be_made_is_refused(kwargs, words):
    with pytest.raises(VisionError, match=words):
        RobotMarkers(**kwargs)


def test_two_markers_of_a_setup_may_not_share_an_id():
    with pytest.raises(VisionError, match="marker id 3 is used by the robot and the floor"):
        check_ids(RobotMarkers(), FloorMarkers({3: (0.0, 0.0)}))
    with pytest.raises(VisionError, match="outside the dictionary"):
        check_ids(RobotMarkers(), FloorMarkers({77: (0.0, 0.0)}))
    check_ids(RobotMarkers(), FloorMarkers(), CharucoSpec())


def test_the_sheet_prints_markers_at_their_size_and_a_pdf_of_a4_pages(tmp_path):
    pngs = write_sheet(tmp_path / "sheet.png")  # a PNG a page, at 300 dpi
    assert [p.name for p in pngs] == ["sheet-1.png", "sheet-2.png", "sheet-3.png"]
    assert not (tmp_path / "sheet.png").exists()
    img = cv2.imread(str(pngs[0]), cv2.IMREAD_GRAYSCALE)
    from tensegrity.vision.locate import Detector

    seen = Detector().detect(img)
    assert set(range(12)) <= set(seen)
    px_per_mm = 300 / 25.4
    for i in range(12):
        side = np.linalg.norm(seen[i][1] - seen[i][0])
        assert side / px_per_mm == pytest.approx(20.0, abs=0.3)
    import re

    floor_page = Detector().detect(cv2.imread(str(pngs[1]), cv2.IMREAD_GRAYSCALE))
    assert set(FloorMarkers().places) <= set(floor_page)  # page two: the floor markers
    (pdf_path,) = write_sheet(tmp_path / "sheet.pdf")
    pdf = pdf_path.read_bytes()
    boxes = [
        tuple(round(float(v)) for v in m.split()[2:])
        for m in re.findall(rb"/MediaBox \[([^\]]*)\]", pdf)
    ]
    # A4 in points: robot cards, floor markers (portrait), the board (landscape)
    assert boxes == [(595, 842), (595, 842), (842, 595)]
    with pytest.raises(VisionError, match=r"\.pdf"):
        write_sheet(tmp_path / "sheet.txt")


# calibration files
def test_a_calibration_file_round_trips_and_a_bad_one_says_what_is_wrong(tmp_path):
    c = calibration_mod.pinhole(640, 480, 55.0)
    path = c.save(tmp_path / "cam.json")
    back = calibration_mod.load(path)
    assert np.allclose(back.K, c.K) and back.size == (640, 480)
    with pytest.raises(VisionError, match="tensegrity camera calibrate"):
        calibration_mod.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(VisionError, match="no calibration file"):
        calibration_mod.load(tmp_path / "bad.json")
    with pytest.raises(VisionError, match="calibrate at the resolution"):
        back.check_frame(np.zeros((720, 1280, 3), np.uint8))
    good = json.loads(path.read_text())
    for key, value, words in [
        ("size", "1280x720", r"'size' must be two whole numbers of pixels.*found '1280x720'"),
        ("size", [640.5, 480], r"'size' must be two whole numbers"),
        ("K", [[1, 2], [3, 4]], r"'K' must be a 3x3 array"),
        ("dist", "none", r"'dist' must be 4, 5 or 8 numbers"),
        ("K", None, r"has no 'K'"),
    ]:
        data = {k: v for k, v in good.items() if not (k == key and value is None)}
        if value is not None:
            data[key] = value
        (tmp_path / "garbled.json").write_text(json.dumps(data))
        with pytest.raises(VisionError, match=words):
            calibration_mod.load(tmp_path / "garbled.json")


# the low-pass the firmware selects
def _amplitude_through(dlpf_cfg: int, hz: float) -> float:
    from tensegrity.vboard import Mpu6050

    chip = Mpu6050(seed=0)
    chip.write(0x6B, b"\x00")  # awake
    chip.write(0x1A, bytes([dlpf_cfg]))
    out = []
    for k in range(2000):  # 2 s of a 1-g sine at the chip's 1-kHz internal rate
        a = math.sin(2 * math.pi * hz * k / 1000)
        chip.feed(0.001, np.array([a, 0.0, 0.0]), np.zeros(3))
        if k >= 1000:
            raw = int.from_bytes(chip.read(0x3B, 2), "big", signed=True)
            out.append(raw / 16384 - chip.accel_bias_g[0])
    return (max(out) - min(out)) / 2


def test_the_virtual_mpu6050_filters_as_its_dlpf_config_says():
    # DLPF_CFG 3 (44 Hz, what the firmware sets): a 200-Hz vibration is mostly gone
    assert _amplitude_through(3, 200.0) < 0.15
    assert _amplitude_through(3, 5.0) > 0.95  # a slow tilt goes through
    # DLPF_CFG 0 (260 Hz): the vibration goes through
    assert _amplitude_through(0, 200.0) > 0.55


# sources
def test_an_mjpeg_stream_gives_its_frames_with_their_timestamps():
    from tensegrity.vision.sources import MjpegSource

    frames = [np.full((48, 64, 3), 40 * k, np.uint8) for k in range(3)]

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            for k, f in enumerate(frames):
                data = cv2.imencode(".jpg", f)[1].tobytes()
                self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n")
                self.wfile.write(f"Content-Length: {len(data)}\r\n".encode())
                self.wfile.write(f"X-Timestamp: {100.0 + k / 30:.6f}\r\n\r\n".encode())
                self.wfile.write(data + b"\r\n")

        def log_message(self, *a):
            pass

    server = socketserver.TCPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.handle_request, daemon=True).start()
    try:
        src = MjpegSource(f"http://127.0.0.1:{server.server_address[1]}/stream")
        got = [src.read() for _ in range(3)]
        assert [round(t, 4) for t, _ in got] == [round(100 + k / 30, 4) for k in range(3)]
        assert [int(f.mean()) for _, f in got] == pytest.approx([0, 40, 80], abs=2)
        assert src.read() is None  # the stream ended
        src.close()
    finally:
        server.server_close()


def test_a_device_that_is_nothing_is_said(tmp_path):
    from tensegrity.vision.sources import open_source

    with pytest.raises(VisionError, match="no camera index"):
        open_source(str(tmp_path / "nothing"))
    with pytest.raises(VisionError, match="cannot open the camera"):
        open_source("/dev/video99")  # no such webcam here
    with pytest.raises(VisionError, match="http://"):
        from tensegrity.vision.sources import MjpegSource

        MjpegSource("ftp://example/stream")


# the config
def test_a_camera_tracker_config_is_checked(tmp_path):
    from tensegrity.config import ConfigError, load

    rig = tmp_path / "rig.toml"
    rig.write_text(
        '[robot]\nkind = "strut"\nport = "socket://h:1"\n[tracker]\nkind = "camera"\ndevice = 0\n'
    )
    with pytest.raises(ConfigError, match=r"\[tracker\] calibration"):
        load(rig)
    rig.write_text(
        '[robot]\nkind = "strut"\nport = "socket://h:1"\n[tracker]\nkind = "camera"\n'
        'device = 0\ncalibration = "c.json"\nfloor = {"20" = [1, "x"]}\n'
    )
    with pytest.raises(ConfigError, match=r"floor\.20"):
        load(rig)
    rig.write_text(
        '[robot]\nkind = "strut"\nport = "socket://h:1"\n[tracker]\nkind = "camera"\n'
        'device = "/dev/video0"\ncalibration = "c.json"\nfps = 500\n'
    )
    with pytest.raises(ConfigError, match=r"\[tracker\] fps"):
        load(rig)


# on the simulated webcam
@pytest.fixture(scope="module")
def rig():
    from tensegrity.rigs import CameraSimTrials

    r = CameraSimTrials("intact", seed=3, views=16)
    yield r
    r.close()


@pytest.mark.render
def test_the_calibration_from_rendered_views_finds_the_webcam_it_was(rig):
    c, truth = rig.calibration, rig.spec.calibration()
    assert c.rms_px <= 0.5
    assert c.K[0, 0] == pytest.approx(truth.K[0, 0], rel=0.01)
    assert c.dist[0] == pytest.approx(truth.dist[0], abs=0.02)


@pytest.mark.render
def test_a_poor_calibration_is_refused_with_its_reason(rig):
    views = rig.camera.board_views(9, seed=5)
    with pytest.raises(VisionError, match="at least 12 are needed"):
        calibration_mod.calibrate(views, min_views=12)
    with pytest.raises(VisionError, match="reprojection error"):
        calibration_mod.calibrate(views, max_rms_px=0.01)
    with pytest.raises(VisionError, match="covered"):
        calibration_mod.calibrate(views, min_coverage=0.99)
    blank = [np.zeros_like(v) for v in views]
    with pytest.raises(VisionError, match="found in 0 of 9 views"):
        calibration_mod.calibrate(blank)


@pytest.mark.render
def test_a_trial_through_the_camera_measures_what_the_robot_did(rig, tmp_path):
    from tensegrity.sim.geometry import planar_yaw
    from tensegrity.trackers import wrap

    rig.record_dir = tmp_path / "video"
    result = rig.run(np.array([0.86, 0.03, 0.73]), 0)
    rig.record_dir = None
    d = rig.driver
    a, b = d.ends_at_start, d.ends_at_stop
    true_cm = float(np.linalg.norm((b[:, :2].mean(0) - a[:, :2].mean(0)) * 100))
    assert true_cm > 3  # it went somewhere
    assert abs(result.distance_cm - true_cm) * 10 < 3.0  # mm
    p0, p1 = rig.tracker.pose_at(d.t_start), rig.tracker.pose_at(d.t_stop)
    assert abs(wrap(wrap(p1.yaw_rad - p0.yaw_rad) - planar_yaw(a, b))) < 0.05
    assert result.distance_sd_cm is not None and 0 < result.distance_sd_cm <= 0.3
    assert abs(wrap(result.turn_rad - planar_yaw(a, b))) < 0.05
    video = tmp_path / "video" / "trial-0000.avi"
    cap = cv2.VideoCapture(str(video))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n >= round(result.duration_s * 30) - 1  # the trial's frames, annotated, at 30 fps


@pytest.mark.render
def test_a_robot_spinning_fast_is_followed_and_one_unseen_while_it_spins_is_refused(rig):
    """A full-speed gait spins the simulated robot at about 3 rad/s: followed through its spin
    it is measured right; unseen for a fifth of a second meanwhile (its identical feet then
    anywhere a third of its symmetry round), the trial is refused, never measured on the feet
    it happens to find again."""
    from tensegrity.sim.geometry import planar_yaw
    from tensegrity.trackers import wrap
    from tensegrity.trial import TrialError

    x, d = np.array([0.9, 0.99, 0.83]), rig.driver
    result = rig.run(x, 21)
    truth = planar_yaw(d.ends_at_start, d.ends_at_stop)
    assert abs(truth) > 1.0 and result.stopped_on_yaw  # it spun
    assert abs(wrap(result.turn_rad - truth)) < 0.06

    feed = rig.tracker.feed

    def blind(t, frame):  # the camera sees nothing from 0.3 to 0.5 s into the gait
        if d.ends_at_start is not None and d.t_start + 0.3 <= t <= d.t_start + 0.5:
            frame = np.zeros_like(frame)
        feed(t, frame)

    d.sink = blind
    try:
        d.ends_at_start = None
        with pytest.raises(TrialError, match="found afresh|not seen"):
            rig.run(x, 21)
    finally:
        d.sink = feed


@pytest.mark.render
def test_a_track_that_is_not_the_robot_at_rest_is_refused(rig):
    """After a gait the robot is watched at rest and found afresh from its cards where they can
    be read: a track that ran off by a few millimetres (the wrong feet followed) disagrees and
    is refused; the robot's own track agrees. (In the simulator the struts roll in a gait and
    turn most cards away, so the robot is put down and watched, its cards up.)"""
    from dataclasses import replace as change

    from tensegrity.trackers import TrackingLost

    tracker, d = rig.tracker, rig.driver
    d.reset_for_trial(12)
    tracker.before_trial()
    t_stop = d.now()
    stop = tracker.pose_at(t_stop)
    d.hold(tracker.confirm_s + 0.05)
    tracker.confirm(t_stop, stop)
    frames, gaps, _ = tracker.last_check
    assert frames >= 10 and len(gaps) >= 5 and np.median(gaps) < 1.5  # checked, and agrees
    with tracker._cond:  # the same frames, on a track that ran 6 mm off
        tracker._poses = type(tracker._poses)(
            (tp, change(f, centre=f.centre + np.r_[0.006, 0.0, 0.0]) if tp > t_stop else f)
            for tp, f in tracker._poses
        )
    with pytest.raises(TrackingLost, match=r"found afresh from its cards, is 6\.\d mm"):
        tracker.confirm(t_stop, stop)
    with tracker._cond:  # and one that was found afresh after the stop
        tracker._poses = type(tracker._poses)(
            (tp, change(f, track=f.track + 1) if tp > t_stop else f) for tp, f in tracker._poses
        )
    with pytest.raises(TrackingLost, match="not where its track put it"):
        tracker.confirm(t_stop, stop)


@pytest.mark.render
def test_recording_starts_and_stops_while_frames_come_on_their_own_thread(rig, tmp_path):
    """A live camera feeds the tracker on its thread while the trial's thread opens and closes
    each trial's video: one writer used by both at once crashed the process (FFmpeg's
    "Invalid pts" then a segmentation fault)."""
    from tensegrity.trackers.camera import CameraTracker
    from tensegrity.vision.locate import Locator

    rig.driver.reset_for_trial(2)
    frames = []
    rig.driver.sink = lambda t, f: frames.append(f)
    try:
        rig.driver.hold(0.1)
    finally:
        rig.driver.sink = rig.tracker.feed

    class Source:  # the same real frame, as fast as the tracker takes it
        live = True

        def __init__(self):
            self.t = 0.0

        def read(self):
            self.t += 1 / 30
            return self.t, frames[-1]

        def close(self):
            pass

    tracker = CameraTracker(Locator(rig.calibration, rig.markers, FloorMarkers()), Source())
    try:
        for k in range(25):
            tracker.start_recording(tmp_path / f"t{k}.avi")
            n = tracker.frames
            while tracker.frames < n + 2:  # a frame or two into it, then the next
                threading.Event().wait(0.001)
        tracker.stop_recording()
    finally:
        tracker.close()
    for k in range(25):
        cap = cv2.VideoCapture(str(tmp_path / f"t{k}.avi"))
        ok, frame = cap.read()
        assert ok and frame.shape == frames[-1].shape, k


@pytest.mark.render
def test_a_covered_robot_is_tracking_lost_never_a_pose(rig):
    from tensegrity.trackers import TrackingLost

    feed = rig.tracker.feed
    rig.driver.reset_for_trial(7)
    rig.tracker.before_trial()
    rig.tracker.pose()  # seen

    def sheet(t, frame):
        h, w = frame.shape[:2]
        frame = frame.copy()
        frame[h // 2 - 160 : h // 2 + 160, w // 2 - 160 : w // 2 + 160] = 200
        feed(t, frame)

    rig.driver.sink = sheet
    try:
        rig.driver.hold(0.8)
        with pytest.raises(TrackingLost, match="not seen"):
            rig.tracker.pose()
        with pytest.raises(TrackingLost, match="not seen within"):
            rig.tracker.pose_at(rig.driver.now())
    finally:
        rig.driver.sink = feed


@pytest.mark.render
def test_the_commands_simulate_calibrate_and_check(tmp_path):
    p = cli("camera", "simulate", "--out", str(tmp_path), "--views", "14", "--seconds", "1.5")
    assert p.returncode == 0, p.stderr
    p = cli(
        "camera",
        "calibrate",
        "--images",
        str(tmp_path / "views"),
        "--out",
        str(tmp_path / "camera.json"),
    )
    assert p.returncode == 0, p.stderr
    assert "reprojection error 0." in p.stderr
    p = cli("camera", "check", "--config", "camera.toml", "--snapshot", "snap.png", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "jitter" in p.stderr and "floor found" in p.stderr
    jitter_mm = float(p.stderr.split("jitter ")[1].split(" x ")[0])
    # at rest: the simulated robot itself rocks by about +-1 mm with a 1-s period after it is
    # put down (its centroid's sd over 1.5 s: about 0.7 mm), which the camera sees
    assert jitter_mm < 1.5
    snap = cv2.imread(str(tmp_path / "snap.png"))
    assert snap is not None and snap.shape == (720, 1280, 3)
    p = cli("camera", "markers", "--out", str(tmp_path / "m.pdf"))
    assert p.returncode == 0 and (tmp_path / "m.pdf").stat().st_size > 10_000
    p = cli("camera", "calibrate", "--images", str(tmp_path / "nothing"))
    assert p.returncode == 1 and "no such folder" in p.stderr


@pytest.mark.render
def test_the_simulated_board_camera_streams_to_a_tracker_on_its_own_thread(tmp_path):
    """The MJPEG stream of `tensegrity sim board --camera` (a SimRobot's physics on the wall
    clock behind it, as the board has), read by the tracker's capture thread."""
    import time

    from tensegrity.sim.robot import SimRobot
    from tensegrity.sim.stream import WebcamStream
    from tensegrity.trackers.camera import CameraTracker
    from tensegrity.vision.locate import Locator
    from tensegrity.vision.sources import MjpegSource

    class Board:  # what the stream needs of sim/board.py's SimBoard: the robot, its lock
        def __init__(self):
            self.sim = SimRobot("intact", seed=0)
            self.sim.place_for(0)
            self.sim_lock = threading.RLock()

        def advance(self):
            pass  # the robot lies still

    stream = WebcamStream(Board(), tmp_path / "camera.json", views=12).start()
    try:
        calib = calibration_mod.load(tmp_path / "camera.json")
        assert calib.rms_px < 0.5
        tracker = CameraTracker(
            Locator(calib, stream.markers, FloorMarkers()),
            MjpegSource(stream.url),
            max_age_s=scaled(2.0),
        )
        try:
            tracker.wait_for_floor(scaled(20))  # a loaded machine renders slowly
            tracker.before_trial()  # the floor, then the robot, from frames of the stream
            p = tracker.pose()
            assert abs(time.monotonic() - p.t_s) < scaled(2.0)  # the frames' own timestamps
            assert abs(tracker.pose_at(p.t_s).x_cm - p.x_cm) < 1e-9
            truth = stream.board.sim.markers()[:, :2].mean(0) * 100
            # one frame's fix: 0.02-0.08 cm on an idle or busy machine, once 0.30 cm in a full
            # test run on 2 loaded cores (which frames the floor was located from varies)
            assert np.hypot(p.x_cm - truth[0], p.y_cm - truth[1]) < 0.5  # cm
        finally:
            tracker.close()
    finally:
        stream.close()
