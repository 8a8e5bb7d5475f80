"""What would go wrong at a real board's first power-on, on the strict virtual board: an IMU
that fails or browns out, mpremote on a running board, a host that floods or stops reading,
the link-loss deadline, resets the board made itself, and the rounding of what it reports.

Each test failed on the firmware before the fix it names (docs/hardware.md)."""

import socket
import statistics
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from tensegrity.link.codec import StreamDecoder, encode
from tensegrity.robots.strut import StrutRobot
from tensegrity.vboard import HARD, WDT, VirtualBoard
from tensegrity_protocol import schema

from tests.firmware.virtual import make_root, virtual_board, wait, wait_for_tcp
from tests.timing import scaled, slowdown


def codes(robot):
    return [f.fields()["code"] for f in robot.faults]


def log_texts(robot):
    return [m.fields()["text"] for m in robot.logs]


def test_a_calibration_the_bus_interrupts_leaves_no_bias_from_it(tmp_path):
    # 20.1: after an I2C error the chip's averaging went on while set_speeds was accepted; the
    # bias it then took turned a still robot by more than a radian in 3 s
    with virtual_board(tmp_path, telemetry_hz=50) as board:
        board.imu.gyro_bias_dps = np.array([0.5, -0.5, 2.0])
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.calibrate_imu(200)  # a good one first: its bias is the one to keep
            glitch = threading.Timer(0.4, lambda: setattr(board.imu, "failing", 2))
            glitch.start()
            with pytest.raises(Exception, match="IMU"):
                robot.calibrate_imu(800)  # 4 s at 200 Hz: the bus fails 0.4 s in
            glitch.join()
            # the robot is moved meanwhile (a gait, a hand): 40 deg/s that a calibration still
            # averaging would take for the bias
            board.imu.sample = lambda: (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 40.0]))
            robot.set_speeds([0.8, 0.8, 0.8])
            robot.hold(4.0)
            robot.stop()
            board.imu.sample = lambda: (np.array([0.0, 0.0, 1.0]), np.zeros(3))
            robot.hold(0.3)
            robot.reset_odometry()
            robot.hold(3.0)
            assert abs(robot.telemetry.fields()["yaw"]) < 0.05
            assert any("calibration failed" in t for t in log_texts(robot)), log_texts(robot)
        finally:
            robot.port.close()


def test_an_imu_that_browns_out_is_woken_reported_and_not_calibrated_on_zeros(tmp_path):
    # 20.2: the wake write ran only at construction: a chip that lost power read zeros for
    # ever, with no fault, and a calibration on the zeros was acked
    with virtual_board(tmp_path, telemetry_hz=50) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.hold(0.5)
            assert robot.telemetry.fields()["az"] == pytest.approx(1.0, abs=0.1)
            board.imu.brown_out()
            robot.hold(1.5)
            assert schema.FAULT_IMU in codes(robot)
            assert any("asleep" in t for t in log_texts(robot)), log_texts(robot)
            assert any("initialised again" in t for t in log_texts(robot))
            assert not board.imu.regs[0x6B] & 0x40  # awake again
            assert robot.telemetry.fields()["az"] == pytest.approx(1.0, abs=0.1)
            board.imu.brown_out()  # and once more, as a calibration starts
            with pytest.raises(Exception, match="IMU"):
                robot.calibrate_imu(200)
        finally:
            robot.port.close()


def test_an_imu_lost_with_no_host_is_told_to_the_next_and_no_old_sample_passes_for_new(tmp_path):
    # 36.4: an IMU lost while nobody listened was told to nobody, and telemetry went on
    # repeating its last sample (az 1.065 g, no spread) into the next trial's odometry
    from tensegrity.robots.strut import imu_reading
    from tensegrity.trackers import TrackingLost
    from tensegrity.trackers.imu import ImuTracker

    with virtual_board(tmp_path, telemetry_hz=50) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.hold(0.5)
        assert imu_reading(robot.telemetry)
        robot.close()
        time.sleep(scaled(0.3))
        del board.i2c_devices[0x68]  # the IMU falls off the bus with no host connected
        time.sleep(scaled(0.5))
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.hold(0.5)
            assert schema.FAULT_IMU in codes(robot), codes(robot)
            assert robot.imu_faults >= 1
            frames = []
            for _ in range(10):
                robot.hold(0.05)
                frames.append(robot.telemetry)
            assert not any(imu_reading(m) for m in frames)
            assert all(m.fields()["az"] == pytest.approx(-32.768) for m in frames)
            tracker = ImuTracker(robot, calibrate_samples=0)
            with pytest.raises(TrackingLost, match="no readings"):
                tracker.pose()
            board.i2c_devices[0x68] = board.imu  # back: woken again, samples again
            wait(
                lambda: (robot.hold(0.1), "initialised again" in " ".join(log_texts(robot)))[1],
                5.0,
                "the IMU woken again",
            )
            robot.hold(0.2)
            assert imu_reading(robot.telemetry)
            assert robot.telemetry.fields()["az"] == pytest.approx(1.0, abs=0.1)
            tracker.before_trial()
            tracker.pose()  # a trial from here is measured
            del board.i2c_devices[0x68]  # lost during a trial: refused, even once it is back
            robot.hold(0.3)
            board.i2c_devices[0x68] = board.imu
            wait(lambda: (robot.hold(0.1), imu_reading(robot.telemetry))[1], 5.0, "samples")
            with pytest.raises(TrackingLost, match="during the trial"):
                tracker.pose()
        finally:
            robot.close()


def test_an_imu_that_fails_at_construction_in_an_unexpected_way_leaves_the_firmware_running(
    tmp_path,
):
    # 20.10: only OSError was caught around the IMU's construction: a truncated transfer
    # (IndexError) ended the firmware before it started
    root = make_root(tmp_path / "board", telemetry_hz=20)
    board = VirtualBoard(root)
    board.imu.read = lambda reg, n: b""
    with board:
        wait(lambda: b"IMU:" in board.console, what="the IMU's error")
        robot = StrutRobot(board.device)
        try:
            with pytest.raises(Exception, match="IMU"):
                robot.calibrate_imu(100)
            robot.set_speeds([0.8, 0.8, 0.8])  # acked: the motors run without the IMU
            wait(lambda: all(board.energised()), 2.0, "the gait")
            robot.stop()
        finally:
            robot.close()


def mpremote(device, *args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "mpremote", "connect", device, *args],
        capture_output=True,
        text=True,
        timeout=scaled(timeout),
    )


@pytest.mark.parametrize("profile", ["tinypico", "picow"])
def test_mpremote_works_on_a_board_that_was_running_the_firmware(tmp_path, profile):
    # 20.3: the watchdog the firmware started reset any mpremote session about 2 s in
    root = make_root(tmp_path / "board", profile, telemetry_hz=50)
    with VirtualBoard(root) as board:
        wait(
            lambda: any(e.kind == "wdt" and e.value == 2000 for e in board.events),
            what="the firmware's watchdog",
        )
        time.sleep(1.2)
        script = "import time\nfor i in range(10):\n print('tick', i)\n time.sleep(1)\n"
        p = mpremote(board.device, "exec", script)
        assert p.returncode == 0, p.stderr
        assert p.stdout.split() == [w for i in range(10) for w in ("tick", str(i))]
        p = mpremote(board.device, "fs", "ls", ":strut")
        assert p.returncode == 0 and "app.py" in p.stdout, p.stderr
        (tmp_path / "hello.py").write_text("print('hello from run')\n")
        p = mpremote(board.device, "run", str(tmp_path / "hello.py"))
        assert p.returncode == 0 and "hello from run" in p.stdout, p.stderr
        assert [c for _, c in board.resets if c != 5] == [1]  # soft resets only (mpremote's)
        assert not any(any(e.energised) for e in board.events)


def test_a_flood_of_valid_frames_does_not_starve_telemetry(tmp_path):
    # 20.5: the receive loop read while bytes came: 35 KB/s of heartbeats took telemetry from
    # 49 to 1.3 frames/s
    with virtual_board(tmp_path, telemetry_hz=50) as board:
        s = socket.create_connection(("127.0.0.1", board.tcp_port))
        s.setblocking(False)
        dec = StreamDecoder()
        got = []
        s.sendall(b"\x00" + encode("get_info", 0))
        frames = b"".join(encode("heartbeat", k & 0xFF, host_ms=k) for k in range(1, 257))
        sent = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            try:
                sent += s.send(frames)
            except BlockingIOError:
                pass
            try:
                got += dec.feed(s.recv(65536))
            except BlockingIOError:
                time.sleep(0.0005)
        elapsed = time.monotonic() - t0
        s.close()
        telemetry = sum(m.name == "telemetry" for m in got)
        acks = sum(m.name == "ack" for m in got)
        assert sent / elapsed > 35_000, "the host did not flood"
        assert acks > 500
        assert telemetry / elapsed > 40 / slowdown(), (telemetry, elapsed)


def gait_then_cut(board, s, seq):
    """One set_speeds, then silence: (from the send, from the motors' start) to their stop, ms
    on the board's world clock."""
    t_sent = board.now()
    s.sendall(encode("set_speeds", seq, m1=0.6, m2=0.6, m3=0.6, ttl_ms=0))
    wait(lambda: all(board.energised()), 2.0, "the gait")
    wait(lambda: not any(board.energised()), 2.0, "the stop")
    after = [e for e in board.events if e.t_s > t_sent]
    on = next(i for i, e in enumerate(after) if all(e.energised))
    off = next(e.t_s for e in after[on:] if not any(e.energised))
    return (off - t_sent) * 1000, (off - after[on].t_s) * 1000


def test_link_loss_stops_the_motors_within_the_timeout_of_the_last_command(tmp_path):
    # 20.6: the stop came 251-262 ms after the last command against the 250 ms the spec gives
    with virtual_board(tmp_path, telemetry_hz=20) as board:
        s = socket.create_connection(("127.0.0.1", board.tcp_port))
        dec = StreamDecoder()
        s.sendall(b"\x00" + encode("get_info", 0))
        time.sleep(0.3)
        delays, acted = [], []
        for k in range(8):
            delay, from_start = gait_then_cut(board, s, 1 + k)
            delays.append(delay)
            acted.append(from_start)  # from the command's taking effect
            dec.feed(s.recv(65536))
            time.sleep(0.1)
        s.close()
        # from the moment the firmware acted on the command (its receipt): the firmware's own
        # timeout, whatever the machine's load did to the command's transit
        assert min(acted) >= 235, acted
        assert statistics.median(acted) <= 250, acted
        # from the host's send: the transit to the board is in the figure, and on a busy
        # machine the board's loop reads the socket late (a median of 250.3 ms was seen with
        # six busy processes beside the suite), which is the scheduler's, not the firmware's
        assert min(delays) >= 240, delays
        assert statistics.median(delays) <= 250 + 5 * (slowdown() - 1), delays
        if slowdown() < 1.5:
            assert max(delays) <= 252, delays


def test_a_stuck_i2c_bus_does_not_delay_the_link_loss_stop(tmp_path):
    # 36.5: with the ports' default I2C timeout (50 ms) each try to wake an IMU on a stuck bus
    # blocked the loop, and a stop due meanwhile came up to 50 ms late (258 ms against 250)
    with virtual_board(tmp_path, telemetry_hz=20) as board:
        s = socket.create_connection(("127.0.0.1", board.tcp_port))
        s.sendall(b"\x00" + encode("get_info", 0))
        time.sleep(0.3)
        board.i2c_stuck = True
        time.sleep(0.3)  # the IMU fails: fault 3, and a try to wake it every 500 ms from now
        acted = []
        for k in range(30):
            acted.append(gait_then_cut(board, s, 1 + k)[1])
            s.recv(65536)
            time.sleep(0.05 + 0.013 * k)  # the cuts fall at every phase of the 500 ms tries
        s.close()
        late = [round(a, 1) for a in acted if a > 250 + 3 * slowdown()]
        assert min(acted) >= 235, acted
        assert len(late) <= (0 if slowdown() < 1.5 else 2), (late, sorted(acted))


@pytest.mark.parametrize("profile", ["virtual", "picow"])
def test_a_reset_by_the_supervisor_reaches_the_next_host_with_its_cause(tmp_path, profile):
    # 20.7: after repeated task failures the board reset itself and the next host got no fault.
    # On the RP2040 (picow) machine.reset() reads back as a watchdog reset: the firmware's own
    # note still makes it fault 9 with the task, not fault 2
    cause = WDT if profile == "picow" else HARD
    with virtual_board(tmp_path, profile, telemetry_hz=20) as board:
        whole = board.imu.read
        board.imu.read = lambda reg, n: b"\x01" if reg == 0x3B else whole(reg, n)
        wait(lambda: cause in [c for _, c in board.resets[1:]], 20.0, "the supervisor's reset")
        board.imu.read = whole
        wait_for_tcp(board.tcp_port, board)
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.hold(0.3)
            faults = [f.fields() for f in robot.faults if f.fields()["code"] == schema.FAULT_RESET]
            assert [f["detail"] for f in faults] == [(1 + 1) << 8 | cause], robot.faults
            assert schema.FAULT_WATCHDOG_RESET not in codes(robot)
        finally:
            robot.port.close()
        # a reset into maintenance mode, asked for, is not a fault: and nor is a power-on
        board.power_cycle()
        wait(lambda: len(board.resets) >= 3, what="the power cycle")
        wait_for_tcp(board.tcp_port, board)
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.hold(0.3)
            assert codes(robot) == []
        finally:
            robot.port.close()


def test_telemetry_reports_motor_speeds_rounded_as_the_spec_says(tmp_path):
    # 20.9: m * 127 // 32767 floored: set_speeds -0.2 read back as -26/127, the spec gives -25
    with virtual_board(tmp_path, telemetry_hz=50) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.command("set_speeds", m1=-0.2, m2=0.5, m3=-1.0, ttl_ms=0)
            robot.hold(0.6)  # past the start's kick at full speed
            raw = robot.telemetry.raw
            names = [f[0] for f in schema.BY_NAME["telemetry"][3]]
            m = [raw[names.index(n)] for n in ("m1", "m2", "m3")]
            assert m == [-25, 64, -127], m
            robot.stop()
        finally:
            robot.port.close()


def test_a_usb_host_that_stops_reading_stalls_nothing(tmp_path):
    # 20.10: a blocking write to the USB serial inside the link task stopped every task, the
    # watchdog's feeding with them, when the host stopped reading
    root = make_root(tmp_path / "board", telemetry_hz=500)
    with VirtualBoard(root) as board:
        robot = StrutRobot(board.device)
        try:
            robot.hold(0.5)
            time.sleep(10.0)  # the host reads nothing: the USB FIFO and the pty's buffers fill
            assert [c for _, c in board.resets] == [1]
            robot.hold(0.5)
            robot.set_speeds([0.3, 0.3, 0.3])  # answered as before
            wait(lambda: all(board.energised()), 2.0, "the gait")
            robot.stop()
        finally:
            robot.close()


def test_a_usb_host_that_writes_as_fast_as_it_can_stalls_nothing(tmp_path):
    # 36.8: the strict board's world blocked writing the host's bytes to the interpreter while
    # the interpreter waited on the world (an IMU read): no telemetry, no link-loss stop and no
    # watchdog from then on, after about 6.5 KB. A USB device makes its host wait instead
    import serial

    root = make_root(tmp_path / "board", telemetry_hz=50)
    with VirtualBoard(root) as board:
        robot = StrutRobot(board.device)  # the host that reads, on the same port
        flood = serial.serial_for_url(board.device, timeout=1, write_timeout=scaled(20))
        frames = b"".join(encode("heartbeat", k & 0xFF, host_ms=k) for k in range(1, 257))
        done = []

        def writer():
            try:
                for _ in range(60):  # 200 KB
                    flood.write(frames)
                done.append(True)
            except serial.SerialTimeoutException:
                done.append(False)

        try:
            robot.hold(0.3)
            t = threading.Thread(target=writer, daemon=True)
            before = robot.message_counts["telemetry"]
            t0 = time.monotonic()
            t.start()
            while t.is_alive() and time.monotonic() - t0 < scaled(30):
                robot._pump()
                time.sleep(0.01)
            elapsed = time.monotonic() - t0
            assert done == [True], "the host's writes never completed: the board stalled"
            rate = (robot.message_counts["telemetry"] - before) / elapsed
            assert rate > 25 / slowdown(), (rate, elapsed)  # the board kept streaming
            assert [c for _, c in board.resets] == [1]  # and feeding its watchdog
            flood.close()
            time.sleep(scaled(0.5))  # the board reads the flood's last bytes
            robot.close()
            robot = StrutRobot(board.device)  # its own session: the flood's seqs are not its
            robot.set_speeds([0.3, 0.3, 0.3])  # answered afterwards as before
            wait(lambda: all(board.energised()), 2.0, "the gait")
            robot.port.close()  # the link goes quiet: the link-loss stop
            wait(lambda: not any(board.energised()), 2.0, "the link-loss stop")
        finally:
            flood.close()
            robot.port.close()


def test_frames_stay_whole_when_the_host_reads_slower_than_the_board_sends(tmp_path):
    # a host that reads in bursts: the board drops what its socket cannot take, frames whole
    # and the connection kept (partial writes themselves: fw_test_links.py)
    with virtual_board(tmp_path, telemetry_hz=500) as board:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        s.connect(("127.0.0.1", board.tcp_port))
        s.sendall(b"\x00" + encode("get_info", 0))
        dec = StreamDecoder()
        got = []
        for _ in range(4):
            time.sleep(1.0)  # not reading: the board's send buffer fills
            s.setblocking(False)
            try:
                while True:
                    data = s.recv(65536)
                    if not data:
                        break
                    got += dec.feed(data)
            except BlockingIOError:
                pass
            s.setblocking(True)
        s.close()
        bad = {k: v for k, v in dec.counters.items() if v and k != "frames"}
        assert sum(m.name == "telemetry" for m in got) > 100
        assert not bad, bad


def test_a_new_tcp_host_is_answered_before_its_get_info(tmp_path):
    # 20.10: the seq filter kept the old host's numbering: a new host's first commands (seq 0,
    # 1, ...) were dropped without an answer until its get_info
    with virtual_board(tmp_path, telemetry_hz=0) as board:
        first = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        for _ in range(20):  # its seq goes past 0..19
            first.command("heartbeat", host_ms=0)
        first.port.close()
        s = socket.create_connection(("127.0.0.1", board.tcp_port))
        s.sendall(b"\x00" + encode("stop", 0))
        dec = StreamDecoder()
        got = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < scaled(1.0) and not got:
            s.settimeout(0.2)
            try:
                got = [m for m in dec.feed(s.recv(4096)) if m.name in ("ack", "nack")]
            except TimeoutError:
                pass
        s.close()
        assert [(m.name, m.fields()["acked_seq"]) for m in got] == [("ack", 0)]


@pytest.mark.parametrize("broken", ["config cut short", "tcp port taken"])
def test_a_firmware_that_cannot_start_says_why_and_stays_safe(tmp_path, broken):
    # a config.json whose write was cut, or a TCP port another program holds: the firmware's
    # setup raised before it took the watchdog over, and the board sat at the REPL, silent on
    # its link, the watchdog fed for ever. Now it says why on USB, refuses every command and
    # leaves the reason in strut.err, its watchdog running
    from tensegrity.link.session import CommandRefused

    held = None
    if broken == "tcp port taken":
        held = socket.socket()
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        port = held.getsockname()[1]
        root = make_root(
            tmp_path / "board", link="tcp", tcp_port=port, tcp_host="127.0.0.1", wifi_ssid="lab"
        )
    else:
        root = make_root(tmp_path / "board")
        cfg = (root / "strut" / "config.json").read_text()
        (root / "strut" / "config.json").write_text(cfg[: len(cfg) // 2])
    try:
        with VirtualBoard(root) as board:
            wait(lambda: b"cannot start" in board.console, what="the reason on the console")
            with pytest.raises(CommandRefused) as e:
                StrutRobot(board.device)
            assert "the board says: the firmware cannot start" in str(e.value), e.value
            why = (root / "strut.err").read_text()
            assert why.startswith("the firmware cannot start: "), why
            kind = "OSError" if held is not None else "ValueError"
            assert kind in why and kind in str(e.value), why
            import serial

            dec = StreamDecoder()
            with serial.serial_for_url(board.device, timeout=scaled(0.5)) as port:
                port.write(encode("set_speeds", 5, m1=1.0, m2=1.0, m3=1.0, ttl_ms=0))
                got = dec.feed(port.read(4096))
            assert [(m.name, m.raw[2]) for m in got if m.name == "nack"] == [("nack", 8)], got
            assert not any(board.energised()) and not board.energised_events()
            time.sleep(scaled(2.5))  # longer than the watchdog's 2 s: fed, so no reset
            assert len(board.resets) == 1, board.resets
    finally:
        if held is not None:
            held.close()
