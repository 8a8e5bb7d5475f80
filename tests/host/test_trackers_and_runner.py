"""Trackers, the hardware trial runner, the operator, robot configs, drive and monitor."""

import math
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
from tensegrity.config import ConfigError, load
from tensegrity.prompts import ConsoleOperator
from tensegrity.trackers import Pose, TrackingLost, yaw_from_quaternion
from tensegrity.trackers.manual import ManualTracker
from tensegrity.trackers.mocap import MocapTracker
from tensegrity.trial import RobotTrials, TrialError, TrialResult

from tests.timing import scaled

from .fake_qik import FakeQik


class FakeMocap:
    """A generated libmotioncapture-like stream: a body moving at a speed, turning at a rate."""

    def __init__(self, speed_m_s=0.1, yaw_rate=0.0, drop_after_s=None, rate_hz=100):
        self.t0 = time.monotonic()
        self.speed, self.yaw_rate, self.drop_after_s = speed_m_s, yaw_rate, drop_after_s
        self.period = 1.0 / rate_hz
        self.rigidBodies = {}

    def waitForNextFrame(self):
        time.sleep(self.period)
        t = time.monotonic() - self.t0
        if self.drop_after_s is not None and t > self.drop_after_s:
            self.rigidBodies = {}
            return
        yaw = self.yaw_rate * t
        q = SimpleNamespace(w=math.cos(yaw / 2), x=0.0, y=0.0, z=math.sin(yaw / 2))
        self.rigidBodies = {
            "robot": SimpleNamespace(position=(self.speed * t, 0.0, 0.05), rotation=q)
        }


class Recorder:
    def __init__(self):
        self.calls = []

    def set_speeds(self, x):
        self.calls.append(("set", tuple(x)))

    def stop(self):
        self.calls.append(("stop",))

    def close(self):
        pass


def wait_pose(tracker, timeout_s=2.0):
    deadline = time.monotonic() + scaled(timeout_s)
    while True:
        try:
            return tracker.pose()
        except TrackingLost:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def test_yaw_from_quaternion():
    a = 0.8
    assert yaw_from_quaternion(math.cos(a / 2), 0, 0, math.sin(a / 2)) == pytest.approx(a)


def test_mocap_trial_measures_distance_over_three_seconds():
    tracker = MocapTracker(FakeMocap(speed_m_s=0.1), "robot")
    wait_pose(tracker)
    robot = Recorder()
    trials = RobotTrials(robot, tracker, "test", trial_s=1.0)
    r = trials.run(np.array([1.0, 0.0, 1.0]), 0)
    assert r.distance_cm == pytest.approx(10.0, rel=0.15)  # 0.1 m/s for 1 s
    assert r.speed_cm_s == pytest.approx(r.distance_cm / 1.0)
    assert not r.stopped_on_yaw
    assert robot.calls[0] == ("set", (1.0, 0.0, 1.0)) and robot.calls[-1] == ("stop",)
    tracker.close()


def test_mocap_trial_stops_on_yaw_with_the_strike_rule():
    tracker = MocapTracker(FakeMocap(speed_m_s=0.05, yaw_rate=3.0), "robot")
    wait_pose(tracker)
    r = RobotTrials(Recorder(), tracker, "test", trial_s=3.0).run(np.array([0.5] * 3), 0)
    # over 1 rad after about 0.33 s, then 4 strikes at 10 Hz
    assert r.stopped_on_yaw and 0.5 < r.duration_s < 1.2
    tracker.close()


def test_a_dropout_fails_the_trial_and_still_stops_the_robot():
    tracker = MocapTracker(FakeMocap(drop_after_s=0.3), "robot", max_age_s=0.15)
    wait_pose(tracker)
    robot = Recorder()
    with pytest.raises(TrialError, match="not seen for"):
        RobotTrials(robot, tracker, "test", trial_s=2.0).run(np.array([1.0, 1.0, 1.0]), 0)
    assert robot.calls[-1] == ("stop",)
    tracker.close()


def test_manual_tracker_through_scripted_answers():
    answers = iter(["", "abc", "12.5", "y"])
    tracker = ManualTracker(ask=lambda prompt: next(answers))
    r = RobotTrials(Recorder(), tracker, "manual", trial_s=0.2).run(np.array([0.5] * 3), 0)
    assert r.distance_cm == 12.5 and r.stopped_on_yaw
    assert r.speed_cm_s == pytest.approx(12.5 / 0.2)
    lost = ManualTracker(ask=lambda prompt: "lost")
    with pytest.raises(TrialError, match="could not measure"):
        RobotTrials(Recorder(), lost, "manual", trial_s=0.1).run(np.array([0.5] * 3), 0)


def test_console_operator_keep_retry_zero():
    answers = iter(["", "x", "r", "", "z", "", "k"])
    said = []
    op = ConsoleOperator(ask=lambda p: next(answers), say=said.append)
    x = np.array([0.1, 0.2, 0.3])
    result = TrialResult(2.0, 6.0, 3.0, False)
    op.before_trial(0, x)
    assert op.after_trial(0, x, result) == "retried"
    op.before_trial(0, x)
    assert op.after_trial(0, x, result) == "zeroed"
    op.before_trial(1, x)
    assert op.after_trial(1, x, result) == "kept"
    assert "  answer k, r or z" in said


def write(tmp_path, text):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_configs_are_validated_with_the_bad_key_named(tmp_path):
    with pytest.raises(ConfigError, match=r'\[robot\] kind: expected one of "qik", "strut"'):
        load(write(tmp_path, '[robot]\nkind = "tank"\nport = "x"\n'))
    with pytest.raises(ConfigError, match=r"\[robot\]: unknown key\(s\) baudrate"):
        load(write(tmp_path, '[robot]\nkind = "qik"\nport = "x"\nbaudrate = 9600\n'))
    with pytest.raises(ConfigError, match="port: expected .*; it is missing"):
        load(write(tmp_path, '[robot]\nkind = "qik"\n'))
    with pytest.raises(ConfigError, match='"imu" is the strut board\'s own odometry'):
        load(write(tmp_path, '[robot]\nkind = "qik"\nport = "x"\n[tracker]\nkind = "imu"\n'))
    with pytest.raises(ConfigError, match="rigid_body: expected .*; it is missing"):
        load(
            write(
                tmp_path,
                '[robot]\nkind = "strut"\nport = "x"\n[tracker]\nkind = "mocap"\n'
                'system = "vicon"\nhostname = "h"\n',
            )
        )
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(write(tmp_path, "[robot\n"))
    cfg = load(write(tmp_path, '[robot]\nkind = "qik"\nport = "x"\n'))
    assert cfg["tracker"] == {"kind": "manual"}


QIK = '[robot]\nkind = "qik"\nport = "x"\n'
STRUT = '[robot]\nkind = "strut"\nport = "x"\n'


@pytest.mark.parametrize(
    "text, table_key, found",
    [
        ('[robot]\nkind = "strut"\nport = 7777\n', "[robot] port", "an integer 7777"),
        (QIK + 'baud = "fast"\n', "[robot] baud", "a string 'fast'"),
        (QIK + 'timeout_s = "x"\n', "[robot] timeout_s", "a string 'x'"),
        (QIK + "baud = 100\n", "[robot] baud", "an integer 100"),
        (QIK + 'motors = "abc"\n', "[robot] motors", "a string 'abc'"),
        (QIK + "motors = [1, 2, 3]\n", "[robot] motors", "an array [1, 2, 3]"),
        (
            QIK + "motors = [{device = 0, channel = 0}, {device = 0, channel = 1}, "
            "{device = 1, channel = 5}]\n",
            "[robot.motors[2]] channel",
            "an integer 5",
        ),
        (STRUT + 'baud = "fast"\n', "[robot] baud", "a string 'fast'"),
        (STRUT + "ttl_ms = true\n", "[robot] ttl_ms", "a boolean True"),
        (
            STRUT + '[tracker]\nkind = "mocap"\nsystem = 5\nhostname = "h"\nrigid_body = "r"\n',
            "[tracker] system",
            "an integer 5",
        ),
        (STRUT + '[tracker]\nkind = "sonar"\n', "[tracker] kind", "a string 'sonar'"),
        (STRUT + '[tracker]\nkind = "world"\n', "[tracker] url", "it is missing"),
        (STRUT + '[trial]\ntrial_s = "3"\n', "[trial] trial_s", "a string '3'"),
        (STRUT + '[trial]\nyaw_rule = "loose"\n', "[trial] yaw_rule", "a string 'loose'"),
        (STRUT + "[operator]\nkind = 1\n", "[operator] kind", "an integer 1"),
        (STRUT + "tracker = 3\n", "[robot]: unknown key(s) tracker", None),
        ('robot = "strut"\n', "[robot]: expected a table", "a string 'strut'"),
    ],
)
def test_every_config_error_names_the_file_table_key_found_and_expected(
    tmp_path, text, table_key, found
):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load(path)
    message = str(e.value)
    assert message.startswith(f"{path}: ") and table_key in message, message
    assert found is None or f"found {found}" in message or found in message, message
    assert "expected" in message or "allowed" in message, message


def test_an_unknown_key_names_its_file(tmp_path):
    path = write(tmp_path, QIK + "bogus = 1\n")
    with pytest.raises(ConfigError, match=f"^{path}: \\[robot\\]: unknown key\\(s\\) bogus"):
        load(path)


def test_drive_runs_a_gait_on_the_qik_with_manual_tracking(tmp_path):
    fake = FakeQik()
    try:
        cfg = write(
            tmp_path,
            f'[robot]\nkind = "qik"\nport = "{fake.device_path}"\nkick_ms = 0\n'
            '[tracker]\nkind = "manual"\n',
        )
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "tensegrity",
                "drive",
                "--robot",
                str(cfg),
                "1",
                "0",
                "1",
                "--seconds",
                "0.3",
            ],
            input="9\nn\n",
            capture_output=True,
            text=True,
            timeout=scaled(60),
        )
        assert p.returncode == 0, p.stderr
        assert "9.00 cm in 0.30 s; speed 30.00 cm/s" in p.stdout
        assert bytes([0xAA, 0, 0x08, 127]) in fake.packets
        assert fake.packets[-3:] == [
            bytes([0xAA, 0, 0x08, 0]),
            bytes([0xAA, 0, 0x0C, 0]),
            bytes([0xAA, 1, 0x08, 0]),
        ]
    finally:
        fake.close()


def test_interrupting_the_runner_mid_trial_leaves_stop_bytes_last(tmp_path):
    fake = FakeQik()
    try:
        cfg = write(tmp_path, f'[robot]\nkind = "qik"\nport = "{fake.device_path}"\nkick_ms = 0\n')
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tensegrity",
                "drive",
                "--robot",
                str(cfg),
                "1",
                "1",
                "1",
                "--seconds",
                "20",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + scaled(30)
        while bytes([0xAA, 1, 0x08, 127]) not in fake.packets and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)  # mid-trial, while it resends the speeds
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=scaled(20))
        assert proc.returncode == 130, err
        time.sleep(0.1)
        assert fake.packets[-3:] == [
            bytes([0xAA, 0, 0x08, 0]),
            bytes([0xAA, 0, 0x0C, 0]),
            bytes([0xAA, 1, 0x08, 0]),
        ]
        assert all(s["m0"] == 0 and s["m1"] == 0 for s in fake.devices.values())
    finally:
        fake.close()


def test_imu_tracker_and_monitor_on_the_virtual_board():
    from tensegrity.robots.strut import StrutRobot
    from tensegrity.trackers.imu import ImuTracker

    from tests.firmware.virtual import virtual_board

    with virtual_board() as board:
        url = f"socket://127.0.0.1:{board.tcp_port}"
        robot = StrutRobot(url)
        tracker = ImuTracker(robot)  # calibrates the gyro: the board's is off by up to 20 deg/s
        tracker.before_trial()
        robot.hold(1.0)
        pose = tracker.pose()
        assert abs(pose.yaw_rad) < 0.02  # still: no turn after calibration
        robot.port.close()
        p = subprocess.run(
            [sys.executable, "-m", "tensegrity", "monitor", "--port", url, "--seconds", "2.5"],
            capture_output=True,
            text=True,
            timeout=scaled(60),
        )
        assert p.returncode == 0, p.stderr
        assert "board 'virtual'" in p.stdout
        rates = [float(line.split()[0]) for line in p.stdout.splitlines()[1:]]
        assert len(rates) >= 2 and all(40 <= r <= 70 for r in rates)  # 50 Hz telemetry


def test_a_killed_runner_is_stopped_by_the_qik_serial_timeout(tmp_path):
    fake = FakeQik()
    try:
        cfg = write(
            tmp_path,
            f'[robot]\nkind = "qik"\nport = "{fake.device_path}"\nkick_ms = 0\ntimeout_s = 0.5\n',
        )
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tensegrity",
                "drive",
                "--robot",
                str(cfg),
                "1",
                "1",
                "1",
                "--seconds",
                "20",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + scaled(30)
        while fake.devices[1]["m0"] != 127 and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.kill()  # SIGKILL: no stop bytes can be sent
        proc.wait()
        killed = time.monotonic()
        while fake.devices[0]["m0"] and time.monotonic() < killed + 3:
            time.sleep(0.01)
        assert all(s["m0"] == 0 and s["m1"] == 0 for s in fake.devices.values())
        assert time.monotonic() - killed < 1.0  # the 0.524-s timeout set at connect
    finally:
        fake.close()


def test_learn_on_hardware_asks_the_operator_and_journals_every_decision(tmp_path):
    fake = FakeQik()
    try:
        cfg = write(
            tmp_path,
            f'[robot]\nkind = "qik"\nport = "{fake.device_path}"\nkick_ms = 0\n'
            '[tracker]\nkind = "manual"\n[trial]\ntrial_s = 0.2\n',
        )
        # trial 1: measured 6 cm, retried; again 9 cm, kept; trial 2: 3 cm, zeroed
        script = "\n6\nn\nr\n\n9\nn\nk\n\n3\ny\nz\n"
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "tensegrity",
                "learn",
                "--robot",
                str(cfg),
                "--trials",
                "2",
                "--seed",
                "1",
                "--out",
                str(tmp_path / "run"),
                "--no-plot",
            ],
            input=script,
            capture_output=True,
            text=True,
            timeout=scaled(120),
        )
        assert p.returncode == 0, p.stderr
        import json

        records = [json.loads(line) for line in (tmp_path / "run" / "trials.jsonl").open()]
        assert [r["status"] for r in records] == ["retried", "kept", "zeroed"]
        assert [r["distance_cm"] for r in records] == [6.0, 9.0, 3.0]
        assert records[0]["x"] == records[1]["x"]  # a retry runs the same gait
        assert records[2]["stopped_on_yaw"] is True
    finally:
        fake.close()


def test_controller_errors_during_a_trial_fail_it():
    class ErrRobot(Recorder):
        def __init__(self):
            super().__init__()
            self.reads = 0

        def errors(self):
            self.reads += 1
            return {0: ["serial timeout"]} if self.reads == 1 else {0: [], 1: ["frame error"]}

    answers = iter(["5", "n"])
    tracker = ManualTracker(ask=lambda prompt: next(answers))
    robot = ErrRobot()
    with pytest.raises(TrialError, match="frame error"):
        RobotTrials(robot, tracker, "t", trial_s=0.1).run(np.array([0.5] * 3), 0)
    assert robot.reads == 2 and robot.calls[-1] == ("stop",)


def test_a_scheduled_tracker_is_asked_for_each_poll_s_own_time():
    # the simulated world answers late on a busy machine: a poll that asked for "now" after a
    # late answer asked for a later time each time, and a trial's wait grew without bound
    class Late:
        live = True
        scheduled = True

        def __init__(self):
            self.asked = []

        def pose(self):
            raise AssertionError("a scheduled tracker is asked pose_at")

        def pose_at(self, t):
            self.asked.append(t)
            time.sleep(0.03)  # each answer late by a third of a poll
            return Pose(t, 0.0, 0.0, 0.0)

    tracker = Late()
    RobotTrials(Recorder(), tracker, "test", trial_s=1.0).run(np.array([0.5] * 3), 0)
    t0, polls, end = tracker.asked[0], tracker.asked[1:-1], tracker.asked[-1]
    assert len(polls) == 10
    assert polls == pytest.approx([t0 + (k + 1) / 10 for k in range(10)], abs=1e-9)
    assert end >= polls[-1]


class Tracked:
    """A tracker that says its doubt and numbers its tracks, as the camera does: the robot at
    x = 2 cm a second, found afresh (a new track) at `new_track_at` s, with sd_cm of doubt."""

    live = True
    scheduled = True

    def __init__(self, sd_cm=0.05, new_track_at=None, yaw_sd=0.01):
        self.sd, self.new_track_at, self.yaw_sd = sd_cm, new_track_at, yaw_sd
        self.t0 = None
        self.confirmed = []
        self.confirm_s = 0.05

    def pose_at(self, t):
        self.t0 = t if self.t0 is None else self.t0
        dt = t - self.t0
        track = 2 if self.new_track_at is not None and dt >= self.new_track_at else 1
        return Pose(t, 2.0 * dt, 0.0, 0.0, self.sd, self.yaw_sd, track)

    def pose(self):
        raise AssertionError("a scheduled tracker is asked pose_at")

    def confirm(self, t_stop, stop):
        self.confirmed.append((t_stop, stop.track))

    def close(self):
        pass


def test_a_tracker_s_doubt_is_the_trial_s_and_a_lost_track_refuses_it():
    tracker = Tracked(sd_cm=0.06)
    r = RobotTrials(Recorder(), tracker, "test", trial_s=1.0).run(np.array([0.5] * 3), 0)
    assert r.distance_cm == pytest.approx(2.0, abs=0.3)
    assert r.distance_sd_cm == pytest.approx(math.hypot(0.06, 0.06))
    assert tracker.confirmed and tracker.confirmed[0][1] == 1  # watched at rest, then kept

    robot = Recorder()
    with pytest.raises(TrialError, match=r"found afresh during the trial \(track 1 to 2\)"):
        RobotTrials(robot, Tracked(new_track_at=0.45), "t", trial_s=1.0).run(np.array([0.5] * 3), 0)
    assert robot.calls[-1] == ("stop",)  # stopped at the poll that saw it: not a trial
    assert len(robot.calls) == 2

    with pytest.raises(TrialError, match=r"uncertain by 4\.2 mm"):
        RobotTrials(Recorder(), Tracked(sd_cm=0.3), "t", trial_s=0.3).run(np.array([0.5] * 3), 0)
    with pytest.raises(TrialError, match=r"yaw is uncertain by 0\.200 rad"):
        RobotTrials(Recorder(), Tracked(yaw_sd=0.2), "t", trial_s=0.3).run(np.array([0.5] * 3), 0)
