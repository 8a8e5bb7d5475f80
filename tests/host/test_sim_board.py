"""Firmware in the loop: host -> protocol -> the real firmware -> motors -> the simulated robot
-> IMU -> odometry -> telemetry -> host, under faults."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tensegrity.robots.strut import StrutRobot
from tensegrity.sim.board import SimBoard, WorldClient
from tensegrity_protocol import schema

from tests.firmware.virtual import free_port, make_root, wait_for_tcp
from tests.timing import cpu_wait_s, scaled, slowdown

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


@pytest.fixture
def sim_board(tmp_path):
    port = free_port()
    root = make_root(
        tmp_path / "board",
        "tinypico",
        link="tcp",
        tcp_port=port,
        tcp_host="127.0.0.1",
        wifi_ssid="sim",
        telemetry_hz=50,
    )
    board = SimBoard(root, "intact", seed=3).start()
    board.tcp_port = port
    wait_for_tcp(port, board)
    yield board
    board.close()


def robot_toml(tmp_path, board, tracker="world", url=None):
    world = f"tcp://127.0.0.1:{board.world_port}"
    path = tmp_path / f"board-{tracker}.toml"
    port = url or f"socket://127.0.0.1:{board.tcp_port}"
    tracker_table = f'kind = "world"\nurl = "{world}"' if tracker == "world" else 'kind = "imu"'
    # the host's patience for each ack, scaled for a loaded machine (a board starved of CPU
    # answers late); what the firmware itself does in time is checked on its own clock
    ack = min(1.0, 0.1 * slowdown())
    path.write_text(
        f'[robot]\nkind = "strut"\nport = "{port}"\nack_timeout_s = {ack:.3f}\nretries = 5\n'
        f'[tracker]\n{tracker_table}\n[operator]\nkind = "world"\nurl = "{world}"\n'
    )
    return path


def trials(path):
    return [json.loads(line) for line in (Path(path) / "trials.jsonl").read_text().splitlines()]


def test_learning_through_the_firmware_on_the_simulated_robot(sim_board, tmp_path):
    cfg = robot_toml(tmp_path, sim_board)
    out = tmp_path / "run"
    waited = cpu_wait_s()  # this process's threads (the board's physics among them)
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "learn",
            "--robot",
            str(cfg),
            "--trials",
            "3",
            "--seed",
            "1",
            "--out",
            str(out),
            "--no-plot",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=scaled(300),
    )
    assert p.returncode == 0, p.stderr
    t = trials(out)
    assert len(t) == 3 and all(r["status"] == "kept" for r in t)
    assert max(r["speed_cm_s"] for r in t) > 0.5  # the firmware's PWM moved the robot
    state = WorldClient(f"tcp://127.0.0.1:{sim_board.world_port}").ask(op="state")
    # the physics keeps up with the wall clock, but for the time its threads waited for a
    # CPU (at load 13 on 2 cores it fell 1.1 s behind: the machine's, not the code's)
    waited = cpu_wait_s() - waited
    assert state["drive"] == [0.0, 0.0, 0.0]
    assert sim_board.behind_s < scaled(0.1) + waited, (sim_board.behind_s, waited)


def test_imu_registers_carry_the_simulated_robot(sim_board):
    robot = StrutRobot(f"socket://127.0.0.1:{sim_board.tcp_port}")
    robot.hold(0.5)
    rest = robot.telemetry.fields()
    assert np.linalg.norm([rest["ax"], rest["ay"], rest["az"]]) == pytest.approx(1.0, abs=0.15)
    robot.set_speeds([0.0, 1.0, 0.0])
    robot.hold(1.0)
    state = WorldClient(f"tcp://127.0.0.1:{sim_board.world_port}").ask(op="state")
    assert state["drive"][1] == pytest.approx(1.0) and state["drive"][0] == pytest.approx(-1.0)
    assert min(abs(h) for h in state["rotor_hz"][:2]) > 20  # the motors spin up
    moving = robot.telemetry.fields()
    assert abs(moving["gx"]) + abs(moving["gy"]) + abs(moving["gz"]) > 0.01
    robot.close()


def _energised_until(board, since_s):
    """When the motors were last energised after since_s (board time), from its event log."""
    last = since_s
    for e in board.events:
        if e.t_s >= since_s and any(e.energised):
            last = e.t_s
    return last


@pytest.mark.parametrize("how", ["sigkill", "silence", "close"])
def test_cutting_the_link_mid_trial_stops_the_motors_within_the_timeout(sim_board, how):
    """The stop comes within the 250-ms link timeout and one poll of the cut, on the board's
    event clock; a machine too busy to run the board's interpreter and its bridge on time
    delays that by the time they waited for a CPU, which is allowed for (and said)."""
    url = f"socket://127.0.0.1:{sim_board.tcp_port}"
    board_pid = sim_board.proc.pid
    if how == "sigkill":
        code = (
            "import sys\nfrom tensegrity.robots.strut import StrutRobot\n"
            f"r = StrutRobot({url!r}, ttl_ms=20000)\nr.set_speeds([0.9, 0.1, 0.9])\n"
            "print('running', flush=True)\nr.hold(60)\n"
        )
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "running"
        time.sleep(0.4)
        cut, waited = sim_board.now(), cpu_wait_s(board_pid, 0)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    else:
        robot = StrutRobot(url, ttl_ms=20000)
        robot.set_speeds([0.9, 0.1, 0.9])
        robot.hold(0.4)
        cut, waited = sim_board.now(), cpu_wait_s(board_pid, 0)
        if how == "close":
            robot.port.close()
    time.sleep(0.8)
    waited = cpu_wait_s(board_pid, 0) - waited
    assert not any(sim_board.energised())
    stopped_after = _energised_until(sim_board, cut) - cut
    # link_timeout_ms, and one poll, and what the machine took from the board meanwhile
    assert stopped_after <= 0.25 + 0.05 + waited, (
        f"stopped {stopped_after:.3f} s after the cut: more than 0.25 + 0.05 s, and the board's "
        f"interpreter and its bridge waited only {waited:.3f} s for a CPU meanwhile"
    )
    back = StrutRobot(url)  # the link comes back: the loss is reported
    back.hold(0.2)
    assert schema.FAULT_LINK_LOST in [f.fields()["code"] for f in back.faults]
    back.close()
    if how == "silence":
        robot.port.close()


def test_a_faulty_link_executes_no_command_twice_or_out_of_order(sim_board):
    url = f"faulty://127.0.0.1:{sim_board.tcp_port}?ber=1e-3&burst=0.02&dup=0.05&delay=0.05&seed=7"
    robot = StrutRobot(url, ttl_ms=0)
    start = len(sim_board.events)
    tried, acked = [], []
    for k in range(60):  # distinct speeds for motor 1, each a new command
        v = 0.51 + 0.008 * k
        duty = round((2 * v - 1) * 65535)
        tried.append(duty)
        try:
            robot.set_speeds([v, 0.5, 0.5])
        except Exception:  # noqa: BLE001 - the link lost the command or its ack after retries
            continue
        acked.append(duty)
    robot.stop()
    duties, kicks = [], 0
    enable = sim_board.profile.motor_pins[0][1]
    for e in sim_board.events[start:]:
        if e.kind == "duty" and e.pin == enable:
            if e.value == 65535:  # a kick-start: after a link-loss stop, say
                kicks += 1
            elif e.value != 0 and (not duties or duties[-1] != e.value):
                duties.append(int(e.value))
    # every duty the motor was given is one commanded (a command whose ack was lost may
    # still have run), in the order commanded, once; every acknowledged one ran, but for
    # one that arrived during a kick-start and was overtaken before the kick ended
    assert len(set(duties)) == len(duties)
    index = [min(range(len(tried)), key=lambda i, d=d: abs(tried[i] - d)) for d in duties]
    assert all(abs(tried[i] - d) <= 3 for i, d in zip(index, duties, strict=True))
    assert index == sorted(index)
    ran = {tried[i] for i in index}
    assert sum(a not in ran for a in acked) <= kicks and len(acked) >= 0.8 * len(tried)
    assert sum(robot.port.model.faults.values()) > 20
    robot.close()


def test_a_learning_run_over_a_faulty_link_records_every_trial(sim_board, tmp_path):
    url = f"faulty://127.0.0.1:{sim_board.tcp_port}?ber=1e-4&burst=0.01&dup=0.01&delay=0.01&seed=2"
    cfg = robot_toml(tmp_path, sim_board, url=url)
    out = tmp_path / "run"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tensegrity",
            "learn",
            "--robot",
            str(cfg),
            "--trials",
            "3",
            "--seed",
            "2",
            "--out",
            str(out),
            "--no-plot",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=scaled(300),
    )
    assert p.returncode == 0, p.stderr
    assert [r["trial"] for r in trials(out) if r["status"] == "kept"] == [0, 1, 2]


def test_a_host_killed_mid_trial_resumes_with_no_trial_lost_or_repeated(sim_board, tmp_path):
    cfg = robot_toml(tmp_path, sim_board)
    out = tmp_path / "run"
    args = [
        sys.executable,
        "-m",
        "tensegrity",
        "learn",
        "--robot",
        str(cfg),
        "--trials",
        "4",
        "--seed",
        "5",
        "--no-plot",
        "--quiet",
    ]
    proc = subprocess.Popen(
        [*args, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (out / "trials.jsonl").exists() and len(trials(out)) >= 1 and any(sim_board.energised()):
            break  # a trial after the first is running
        time.sleep(0.01)
    cut = sim_board.now()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(trials(out))
    time.sleep(0.6)
    assert not any(sim_board.energised())  # the board stopped them by itself
    assert _energised_until(sim_board, cut) - cut <= 0.3
    p = subprocess.run(
        [sys.executable, "-m", "tensegrity", "learn", "--resume", str(out), "--no-plot", "--quiet"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=scaled(300),
    )
    assert p.returncode == 0, p.stderr
    t = trials(out)
    assert [r["index"] for r in t] == list(range(len(t))) and len(t) >= done
    assert [r["trial"] for r in t if r["status"] == "kept"] == [0, 1, 2, 3]


def _learn(cfg, out, trials, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "tensegrity", "learn", "--robot", str(cfg), "--trials", str(trials)]
        + ["--seed", "4", "--out", str(out), "--no-plot", "--quiet", *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )


def _wait_for_trials(out, n, proc, timeout_s=120):
    deadline = time.monotonic() + scaled(timeout_s)
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "trials.jsonl").exists() and len(trials(out)) >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"{n} trial(s) not recorded in {timeout_s} s: {proc.poll()}")


def test_a_board_that_dies_mid_learn_is_said_so_with_the_resume_command(sim_board, tmp_path):
    cfg = robot_toml(tmp_path, sim_board)
    out = tmp_path / "run"
    proc = _learn(cfg, out, 30)
    _wait_for_trials(out, 1, proc)
    sim_board.hang()  # the firmware stops dead: no answer to anything from now on
    _, err = proc.communicate(timeout=scaled(120))
    assert proc.returncode == 1, err
    assert "stopped answering" in err and f"tensegrity learn --resume {out}" in err, err
    assert "error in trial" in err and "still unanswered" not in err, err
    assert "Traceback" not in err, err
    done = trials(out)
    assert done and [r["index"] for r in done] == list(range(len(done)))


def test_sigterm_mid_learn_says_how_to_resume_and_exits_143(sim_board, tmp_path):
    cfg = robot_toml(tmp_path, sim_board)
    out = tmp_path / "run"
    proc = _learn(cfg, out, 30)
    _wait_for_trials(out, 1, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=scaled(60))
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM); motors stopped" in err and f"--resume {out}" in err, err
    time.sleep(0.4)
    assert not any(sim_board.energised())


def test_motion_capture_through_the_real_motioncapture_package(tmp_path):
    from tensegrity.trackers.mocap import MocapTracker, connect

    source = connect("mock", "", {"rate": 100, "rigid_bodies": "robot(0.1,0.2,0.05,1,0,0,0)"})
    tracker = MocapTracker(source, "robot")
    deadline = time.monotonic() + scaled(5)
    while time.monotonic() < deadline:
        try:
            pose = tracker.pose()
            break
        except Exception:  # noqa: BLE001 - not seen yet
            time.sleep(0.02)
    assert (pose.x_cm, pose.y_cm, pose.yaw_rad) == pytest.approx((10.0, 20.0, 0.0))
    tracker.close()
    lost = MocapTracker(
        connect("mock", "", {"rate": 100, "rigid_bodies": "other(0,0,0,1,0,0,0)"}), "robot"
    )
    time.sleep(0.3)
    with pytest.raises(Exception, match="not seen yet"):
        lost.pose()
    lost.close()
