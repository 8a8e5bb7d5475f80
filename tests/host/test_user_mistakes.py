"""Mistakes a user makes with files, folders, ports, options and signals, each through the real
command: one line that says what was wrong, never a traceback, and nothing written that was
not asked for. As root (CI, a container) the permission cases drop the capabilities that let
root ignore file modes (setpriv), so that they read as they do for everyone else."""

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from tests.firmware.virtual import free_port
from tests.timing import scaled

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
ENV.setdefault("MUJOCO_GL", "egl")
#: as root, what an ordinary user is: no capability to override file modes
AS_USER = (
    ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--"]
    if os.geteuid() == 0
    else []
)


def cli(*args, cwd=None, timeout=300, prefix=()):
    return subprocess.run(
        [*prefix, sys.executable, "-m", "tensegrity", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=ENV,
        timeout=scaled(timeout),
    )


def one_error_line(p, code=1):
    lines = [line for line in p.stderr.splitlines() if line.strip()]
    return p.returncode == code and len(lines) == 1 and "Traceback" not in p.stderr


def _board_views(n=16, w=1280, h=720):
    """Views of the calibration board as a camera of focal length 900 px sees it at 0.8-1.1 m,
    tilted, across the image: OpenCV's warp of the board's own image (no rendering)."""
    from tensegrity.vision.markers import CharucoSpec

    board = cv2.cvtColor(
        CharucoSpec().board().generateImage((1400, 1000), marginSize=40), cv2.COLOR_GRAY2BGR
    )
    K = np.array([[900.0, 0, w / 2], [0, 900.0, h / 2], [0, 0, 1]])
    rng = np.random.default_rng(0)
    views = []
    for _ in range(n):
        R, _ = cv2.Rodrigues(np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.3, 0.3)]))
        t = np.array([rng.uniform(-0.45, 0.25), rng.uniform(-0.3, 0.15), rng.uniform(0.8, 1.1)])
        scale = 0.4 / 1400  # metres per pixel of the board's image
        H = K @ np.column_stack([R[:, 0] * scale, R[:, 1] * scale, t])
        views.append(cv2.warpPerspective(board, H, (w, h), borderValue=(255, 255, 255)))
    return views


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Board views, their calibration, a video of an empty floor and a camera rig file."""
    d = tmp_path_factory.mktemp("rig")
    (d / "views").mkdir()
    for k, view in enumerate(_board_views()):
        cv2.imwrite(str(d / "views" / f"view-{k:02d}.png"), view)
    p = cli("camera", "calibrate", "--images", str(d / "views"), "--out", str(d / "camera.json"))
    assert p.returncode == 0, p.stderr
    writer = cv2.VideoWriter(str(d / "floor.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (1280, 720))
    for _ in range(10):
        writer.write(np.full((720, 1280, 3), 90, np.uint8))
    writer.release()
    (d / "rig.toml").write_text(
        '[robot]\nkind = "strut"\nport = "socket://127.0.0.1:7777"\n'
        '[tracker]\nkind = "camera"\ndevice = "floor.avi"\ncalibration = "camera.json"\n'
    )
    return d


# files and folders that cannot be written ----------------------------------------------------


@pytest.mark.parametrize(
    "out, words",
    [
        ("nodir/camera.json", "the folder nodir does not exist"),
        ("/proc/nope/camera.json", "the folder /proc/nope does not exist"),
        ("views", "is a folder; give a file's name"),
    ],
)
def test_calibrate_out_that_cannot_be_written_is_said_before_the_views_are_read(rig, out, words):
    p = cli("camera", "calibrate", "--images", "views", "--out", out, cwd=rig)
    assert one_error_line(p) and f"--out {out}: {words}" in p.stderr, p.stderr
    assert not list(rig.glob("*.tmp")) and not (rig / "nodir").exists()


@pytest.mark.parametrize(
    "snapshot, words",
    [
        ("x.jpgg", "OpenCV writes no picture of type '.jpgg'"),
        ("nodir/x.png", "the folder nodir does not exist"),
        ("/proc/nope/x.png", "the folder /proc/nope does not exist"),
    ],
)
def test_a_snapshot_that_cannot_be_written_is_refused_not_reported_written(rig, snapshot, words):
    p = cli("camera", "check", "--config", "rig.toml", "--snapshot", snapshot, cwd=rig)
    assert one_error_line(p) and words in p.stderr, p.stderr
    assert "snapshot:" not in p.stderr and not (rig / snapshot).exists()


def test_a_snapshot_that_can_be_written_is_written(rig):
    p = cli("camera", "check", "--config", "rig.toml", "--snapshot", "snap.png", cwd=rig)
    # an empty floor: the robot is never located (exit 1), and the snapshot shows it
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert "snapshot: snap.png" in p.stderr and cv2.imread(str(rig / "snap.png")) is not None


def test_outputs_on_a_file_system_that_refuses_files_are_said_before_any_work(tmp_path):
    # /proc: the modes say root may write there, the file system says no
    p = cli("sim", "map", "--out", "/proc/x.json")
    assert one_error_line(p) and "the folder /proc cannot be written" in p.stderr, p.stderr
    assert "running" not in p.stderr  # refused before the map's hundreds of trials
    p = cli("camera", "calibrate", "--images", str(tmp_path), "--out", "/proc/c.json")
    assert one_error_line(p) and "the folder /proc cannot be written" in p.stderr, p.stderr


@pytest.mark.parametrize(
    "port, words",
    [
        ("/dev/nonexistent", "no serial port /dev/nonexistent: is the board plugged in"),
        ("socket://127.0.0.1:1", "nothing listens at socket://127.0.0.1:1"),
    ],
)
def test_a_port_that_does_not_open_says_what_to_do(port, words):
    for args in (["monitor", "--port", port, "--seconds", "1"], ["qik", "scan", "--port", port]):
        p = cli(*args)
        assert one_error_line(p) and words in p.stderr, p.stderr
        assert "[Errno" not in p.stderr


def test_simulate_out_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "a_file.txt"
    f.write_text("mine")
    p = cli("camera", "simulate", "--out", str(f))
    assert one_error_line(p) and "is a file; give a folder" in p.stderr, p.stderr
    assert f.read_text() == "mine"


def test_folders_that_may_not_be_read_or_written_are_said_as_for_any_user(tmp_path):
    closed = tmp_path / "closed"
    closed.mkdir(mode=0o000)
    readonly = tmp_path / "readonly"
    readonly.mkdir(mode=0o555)
    try:
        p = cli("camera", "calibrate", "--images", str(closed), "--out", str(tmp_path / "c.json"),
                prefix=AS_USER)  # fmt: skip
        assert one_error_line(p) and "cannot be read: permission denied" in p.stderr, p.stderr
        for out, words in [
            (readonly / "run", "cannot create the run directory"),
            (closed / "run", "cannot be looked into (permission denied)"),
        ]:
            p = cli("learn", "--robot", "function:corners", "--trials", "2", "--out", str(out),
                    prefix=AS_USER)  # fmt: skip
            assert one_error_line(p) and words in p.stderr, p.stderr
        p = cli("camera", "calibrate", "--images", str(closed), "--out", str(readonly / "c.json"),
                prefix=AS_USER)  # fmt: skip
        assert one_error_line(p) and "cannot be written (permission denied)" in p.stderr, p.stderr
    finally:
        closed.chmod(0o755)
        readonly.chmod(0o755)
    assert not list(readonly.iterdir()) and not list(closed.iterdir())


def test_a_run_that_may_not_be_written_is_not_resumed(tmp_path):
    out = tmp_path / "r"
    args = ("--robot", "function:corners", "--trials", "2", "--no-plot", "--quiet")
    assert cli("learn", *args, "--out", str(out)).returncode == 0
    out.chmod(0o555)
    try:
        p = cli("learn", "--resume", str(out), "--trials", "3", prefix=AS_USER)
        assert one_error_line(p) and f"{out} cannot be written (permission denied)" in p.stderr
        check = cli("journal", "check", str(out), prefix=AS_USER)  # reading it still works
        assert check.returncode == 0 and "no problems" in check.stdout, check.stdout
    finally:
        out.chmod(0o755)
    assert len((out / "trials.jsonl").read_text().splitlines()) == 2


def test_key_and_board_config_files_that_cannot_be_used_say_why(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(200, 232)))  # 32 raw bytes, not the key file's hex text
    raw.chmod(0o600)
    url = "socket://127.0.0.1:1"
    for key, words in [
        (raw, "does not hold a key: a key file is 64 hex digits on one line"),
        (tmp_path / "none.key", "there is no key file"),
    ]:
        p = cli("protocol", "check", "--port", url, "--key", str(key))
        assert one_error_line(p) and words in p.stderr, p.stderr
    (tmp_path / "bad.json").write_text("{bad")
    for config, words in [
        (tmp_path / "bad.json", "is not JSON"),
        (tmp_path / "none.json", "there is no board config"),
    ]:
        p = cli("flash", "--port", str(tmp_path / "tty"), "--config", str(config))
        assert one_error_line(p) and words in p.stderr and "[Errno" not in p.stderr, p.stderr


def test_sim_board_camera_with_a_toml_in_no_folder_is_said_at_once(tmp_path):
    p = cli("sim", "board", "--camera", "--toml", "nodir/board.toml", cwd=tmp_path)
    assert one_error_line(p) and "--toml nodir/board.toml: the folder nodir" in p.stderr, p.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_second_sim_board_on_a_taken_port_is_refused_and_the_first_serves_on(tmp_path):
    port = free_port()
    first = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", "sim", "board", "--listen", f"tcp://127.0.0.1:{port}"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + scaled(60)
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert first.poll() is None, first.stderr.read()
                time.sleep(0.1)
        (tmp_path / "two").mkdir()
        p = cli("sim", "board", "--listen", f"tcp://127.0.0.1:{port}", cwd=tmp_path / "two")
        assert one_error_line(p) and "Address already in use" in p.stderr, p.stderr
        assert "another board or program listens there" in p.stderr
        assert not (tmp_path / "two" / "board.toml").exists() and "connect:" not in p.stdout
        assert first.poll() is None
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=scaled(30))


# options that were taken silently, or refused with the wrong words ---------------------------


@pytest.mark.parametrize("value", ["nan", "-1", "0", "inf"])
def test_max_rms_must_be_a_positive_number_of_pixels(tmp_path, value):
    p = cli("camera", "calibrate", "--images", str(tmp_path), "--max-rms", value)
    assert one_error_line(p, 2) and "--max-rms must be a reprojection error in pixels" in p.stderr
    assert "above the limit" not in p.stderr


@pytest.mark.parametrize(
    "args, words",
    [
        (["--port", "socket://127.0.0.1:1", "--seed", "-1"], "--seed must be in 0..4294967295"),
        (["--port", "socket://127.0.0.1:99999"], "the port must be a number from 1 to 65535"),
        (["--port", "socket://127.0.0.1"], "needs a host and a port"),
    ],
)
def test_protocol_check_options_are_refused_with_what_is_allowed(args, words):
    p = cli("protocol", "check", *args)
    assert one_error_line(p, 2) and words in p.stderr, p.stderr
    assert "debug|info" not in p.stderr


def test_a_robot_file_with_a_port_out_of_range_names_the_key(tmp_path):
    (tmp_path / "rig.toml").write_text('[robot]\nkind = "strut"\nport = "socket://h:70000"\n')
    p = cli("drive", "--robot", str(tmp_path / "rig.toml"), "0.5", "0.5", "0.5")
    assert one_error_line(p) and "[robot] port:" in p.stderr and "1 to 65535" in p.stderr


def test_markers_as_png_writes_all_three_pages(tmp_path):
    p = cli("camera", "markers", "--out", str(tmp_path / "m.png"))
    assert p.returncode == 0, p.stderr
    pages = sorted(f.name for f in tmp_path.iterdir())
    assert pages == ["m-1.png", "m-2.png", "m-3.png"], pages
    assert all(cv2.imread(str(tmp_path / f)) is not None for f in pages)
    assert "m-1.png, " in p.stderr and "m-3.png" in p.stderr


def test_a_camera_command_on_a_rig_without_a_tracker_says_the_table_is_missing(tmp_path):
    (tmp_path / "rig.toml").write_text('[robot]\nkind = "strut"\nport = "socket://h:7"\n')
    p = cli("camera", "check", "--config", str(tmp_path / "rig.toml"))
    assert one_error_line(p) and "has no [tracker] table" in p.stderr, p.stderr
    assert "manual" not in p.stderr


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-be"])
def test_a_toml_file_saved_as_utf16_names_the_file_and_the_fix(tmp_path, encoding):
    campaign = tmp_path / "c.toml"
    campaign.write_bytes('name = "x"\n'.encode(encoding))
    if encoding == "utf-16-be":
        campaign.write_bytes(b"\xfe\xff" + campaign.read_bytes())
    p = cli("experiment", str(campaign), "--out", str(tmp_path / "out"))
    assert one_error_line(p) and f"{campaign} is not UTF-8 text" in p.stderr, p.stderr
    assert "it is UTF-16: save it as UTF-8" in p.stderr
    rig = tmp_path / "rig.toml"
    rig.write_bytes('[robot]\nkind = "strut"\nport = "x"\n'.encode("utf-16"))
    p = cli("drive", "--robot", str(rig), "0.5", "0.5", "0.5")
    assert one_error_line(p) and f"{rig} is not UTF-8 text" in p.stderr, p.stderr


def test_a_toml_file_with_a_utf8_byte_order_mark_is_read(tmp_path):
    from tensegrity.config import load

    rig = tmp_path / "rig.toml"
    rig.write_bytes(b"\xef\xbb\xbf" + b'[robot]\nkind = "strut"\nport = "x"\n')
    assert load(rig)["robot"]["port"] == "x"


# signals -------------------------------------------------------------------------------------


def test_sigterm_during_a_camera_command_is_said_and_exits_143(tmp_path):
    """SIGTERM while `camera calibrate` waits on a camera (an MJPEG stream that sends nothing):
    the command says it was terminated, as it does for Ctrl-C, and exits 143."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    connected = threading.Event()

    def accept():
        conn, _ = server.accept()
        conn.recv(4096)
        connected.set()
        time.sleep(scaled(60))
        conn.close()

    threading.Thread(target=accept, daemon=True).start()
    url = f"http://127.0.0.1:{server.getsockname()[1]}/stream"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tensegrity", "camera", "calibrate", "--device", url,
         "--out", str(tmp_path / "c.json")],
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )  # fmt: skip
    try:
        assert connected.wait(scaled(60)), "the command never opened the camera"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=scaled(30))
    finally:
        if proc.poll() is None:
            proc.kill()
        server.close()
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "tensegrity: terminated (SIGTERM)", err
    assert "Traceback" not in err


# the simulated world on a busy machine -------------------------------------------------------


def test_a_world_that_fell_behind_places_at_once_and_says_how_far_behind_it_is(tmp_path):
    """A world whose physics is 40 s behind the wall clock (as on a machine too busy to keep
    up): a pose waits for the physics, hearing about once a second how far behind it still
    is, and placing the robot is answered at once while another thread catches up."""
    from tensegrity.sim.board import SimBoard, WorldClient

    from tests.firmware.virtual import make_root

    board = SimBoard(make_root(tmp_path / "board", "tinypico"), "intact", seed=1)
    board._world_thread.start()
    try:
        with board.sim_lock:
            board._sim_t0 -= 40.0  # the physics thread is not running: 40 s to catch up
        heard = []
        client = WorldClient(f"tcp://127.0.0.1:{board.world_port}", on_wait=heard.append)
        pose = client.ask(op="pose")
        assert pose["lag_s"] == pytest.approx(40.0, abs=scaled(0.5))
        # the pose is the robot's at the wall clock's time of the request, 40 s on
        assert pose["t_s"] - board._sim_start >= 40.0 and "x_cm" in pose
        assert heard and all(0 < lag < 41.0 + len(heard) for lag in heard), heard
        with board.sim_lock:
            board._sim_t0 -= 30.0
        lagging = threading.Thread(target=board.advance, daemon=True)
        lagging.start()  # another thread catches up meanwhile, as the physics thread does
        t = time.monotonic()
        assert client.ask(op="place", attempt=2) == {"ok": True}
        assert time.monotonic() - t < scaled(2.0)
        lagging.join(scaled(5))
        assert not lagging.is_alive()  # it stopped: placing started a new clock
        client.close()
    finally:
        board.close()


def test_a_world_slower_than_real_time_still_answers_a_pose(tmp_path):
    """A machine so busy that the physics runs at half real time (it fell behind and never
    catches up): the physics thread, always behind, took its lock back before a waiting pose
    woke, and the README's walkthrough waited 40 minutes for its first trial. The pose steps
    the physics itself to the time it was asked for, so it comes in about twice the lag."""
    from tensegrity.sim.board import SimBoard, WorldClient

    from tests.firmware.virtual import make_root

    board = SimBoard(make_root(tmp_path / "board", "tinypico"), "intact", seed=1)
    dt = board.sim.params.timestep
    steps = board.sim._steps

    def slow_steps(k, **kw):  # each step takes its own time again in sleep: half real time
        steps(k, **kw)
        time.sleep(k * dt)

    board.sim._steps = slow_steps
    board._start_clock()
    board._world_thread.start()
    board._physics_thread.start()
    try:
        with board.sim_lock:
            board._sim_t0 -= 1.5  # 1.5 s behind, and falling further behind
        time.sleep(0.5)
        client = WorldClient(f"tcp://127.0.0.1:{board.world_port}", on_wait=lambda lag: None)
        t = time.monotonic()
        pose = client.ask(op="pose")
        took = time.monotonic() - t
        assert "x_cm" in pose and pose["lag_s"] > 1.5
        # twice the lag at the request (2.4 times measured at load 12), and what the
        # request's own stepping costs; waiting for the physics thread's own catch-up first
        # took 6.9 times the lag, or for ever
        assert took < 3.5 * pose["lag_s"] + scaled(2.0), (took, pose["lag_s"])
        client.close()
        # a trial's polls, 10 a second for a second: each asks for its own time. Asking for
        # "now" after each late answer doubled the lag at every poll (the walkthrough's
        # first trial had not ended after 18 minutes)
        from tensegrity.trackers.world import WorldTracker

        tracker = WorldTracker(f"tcp://127.0.0.1:{board.world_port}")
        lag = board.lag_s()
        t0 = time.monotonic()
        times = [tracker.pose_at(t0 + (k + 1) / 10).t_s for k in range(10)]
        took = time.monotonic() - t0
        assert times == sorted(times)
        assert took < 3.0 * (lag + 1.0) + scaled(2.0), (took, lag)
        tracker.close()
    finally:
        board.close()


def test_a_silent_world_is_a_clear_tracking_lost_not_a_socket_timeout():
    from tensegrity.sim.board import WorldClient
    from tensegrity.trackers import TrackingLost

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    try:
        client = WorldClient(f"tcp://127.0.0.1:{server.getsockname()[1]}", timeout_s=0.3)
        with pytest.raises(TrackingLost, match="said nothing for 0.3 s about 'place'"):
            client.ask(op="place", attempt=1)
        client.close()
    finally:
        server.close()


def test_a_world_behind_real_time_drives_the_motors_as_they_were_driven_then(tmp_path, monkeypatch):
    """The physics steps to now with each motor drive applied from the moment the firmware
    set it: caught up in one go, after the gait was over (a machine too busy to step it in
    time), the robot moves exactly, bit for bit, as when stepped along with the wall clock."""
    import types

    import numpy as np
    from tensegrity.sim import board as board_mod

    from tests.firmware.virtual import make_root

    clock = [1000.0]
    fake = types.SimpleNamespace(monotonic=lambda: clock[0], sleep=lambda s: None)
    monkeypatch.setattr(board_mod, "time", fake)
    starts, ends = [], []
    for pieces in (1, 12):
        clock[0] = 1000.0
        board = board_mod.SimBoard(make_root(tmp_path / f"b{pieces}", "tinypico"), seed=4)
        try:
            board.place(1)  # the clock starts at 1000
            starts.append(board.sim.markers())
            board._drive_t += [1000.2, 1000.9]  # the firmware's pin changes, as recorded
            board._drive += [(1.0, -1.0, 0.5), (0.0, 0.0, 0.0)]
            for k in range(1, pieces + 1):
                clock[0] = 1000.0 + 1.2 * k / pieces
                board.advance()
            ends.append(board.sim.markers())
        finally:
            board.close()
    np.testing.assert_array_equal(starts[0], starts[1])
    np.testing.assert_array_equal(ends[0], ends[1])
    shift = np.linalg.norm(ends[0][:, :2].mean(0) - starts[0][:, :2].mean(0))
    assert shift > 1e-3  # the 0.7-s gait moved the robot (m)
