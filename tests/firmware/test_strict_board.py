"""The firmware on the strict virtual board: what a TinyPICO, an ESP32-S3 or a Pico W would do.

Each test here failed on the firmware before the fix it names (docs/hardware.md)."""

import json
import time

import pytest
import serial
from tensegrity.link.codec import StreamDecoder, encode, encode_packet
from tensegrity.robots.strut import StrutRobot
from tensegrity.vboard import PWRON, SOFT, WDT, VirtualBoard
from tensegrity_protocol import schema

from tests.firmware.virtual import make_root, virtual_board, wait

PROFILES = ("tinypico", "esp32s3", "picow", "virtual")


def console(board):
    return board.console.decode("utf-8", "replace")


@pytest.mark.parametrize("profile", ["tinypico", "esp32s3", "picow"])
def test_battery_reads_the_voltage_the_world_sets(profile):
    # 1: tinypico and esp32s3 scaled the ADC by 3.3/4095*2 (16x too high), picow by 3 for a
    # 100k/100k divider: 62-106 V, the telemetry encoder raised, the board reboot-looped
    with virtual_board(board=profile, battery_v=3.9, low_battery_v=3.3) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        try:
            robot.hold(1.5)
            assert robot.telemetry.fields()["battery"] == pytest.approx(3.9, abs=0.05)
            board.set_battery(3.1)
            robot.hold(1.5)
            assert robot.telemetry.fields()["battery"] == pytest.approx(3.1, abs=0.05)
            codes = [f.fields()["code"] for f in robot.faults]
            assert schema.FAULT_LOW_BATTERY in codes
            with pytest.raises(Exception, match="faulted"):
                robot.set_speeds([1.0, 1.0, 1.0])
            assert not any(board.energised())
        finally:
            robot.port.close()
        assert "Traceback" not in console(board)


def test_esp32_adc_defaults_to_0_db_and_saturates_near_1_v():
    # the strict board's ADC follows the port: without atten=ATTN_11DB a 1.95 V pin reads full
    # scale; the firmware sets the attenuation and reads calibrated microvolts
    with virtual_board(board="tinypico", battery_v=3.9) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.hold(1.2)
        robot.port.close()
        assert board.pin_voltage(35) == pytest.approx(1.95)


@pytest.mark.parametrize("profile", PROFILES)
def test_no_motor_is_energised_from_power_on_until_configured_and_after_a_watchdog_reset(
    tmp_path, profile
):
    # 4: the TinyPICO's motor 2 enable was GPIO15, pulled up at reset: energised from power-on
    root = make_root(tmp_path / "board", profile, telemetry_hz=0)
    with VirtualBoard(root) as board:
        wait(
            lambda: any(e.kind == "wdt" and e.value == 2000 for e in board.events),
            what="the watchdog started",
        )
        board.hang()  # the firmware locks up: only the watchdog brings it back
        wait(lambda: [c for _, c in board.resets] == [PWRON, WDT], what="a watchdog reset")
        wait(
            lambda: sum(e.kind == "wdt" and e.value == 2000 for e in board.events) == 2,
            what="a second boot",
        )
        assert board.energised_events() == []
        # boot.py drove every motor pin low before main.py configured anything
        for start in [i for i, e in enumerate(board.events) if e.kind == "hello"]:
            first = [e for e in board.events[start + 1 :] if e.kind in ("pin", "pwm")][:6]
            pins = {p for pair in board.profile.motor_pins for p in pair}
            assert {e.pin for e in first} == pins and all(e.value == 0 for e in first)
            assert all(e.kind == "pin" and e.extra == "out" for e in first)


def test_a_watchdog_reset_is_reported_to_the_next_host(tmp_path):
    # 3: the reset cause was never read, so fault 2 was never sent
    with virtual_board(tmp_path) as board:
        wait(
            lambda: any(e.kind == "wdt" and e.value == 2000 for e in board.events),
            what="the watchdog started",
        )
        board.hang()
        wait(lambda: len(board.resets) == 2, what="a watchdog reset")
        from tests.firmware.virtual import wait_for_tcp

        wait_for_tcp(board.tcp_port, board)
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.hold(0.3)
        robot.port.close()
        assert [f.fields()["code"] for f in robot.faults] == [schema.FAULT_WATCHDOG_RESET]


def test_the_watchdog_cannot_be_stopped_survives_a_soft_reset_and_is_fed_at_the_repl(tmp_path):
    # 20.3: at the REPL nobody fed the watchdog the firmware had started: any mpremote session
    # on a running board was reset about 2 s after it began
    root = make_root(tmp_path / "board", telemetry_hz=0)
    with VirtualBoard(root) as board:
        wait(
            lambda: any(e.kind == "wdt" and e.value == 2000 for e in board.events),
            what="the firmware's watchdog",
        )
        port = serial.serial_for_url(board.device, baudrate=115200, timeout=0.05)
        time.sleep(1.2)  # idle: the REPL's knock (CR, Ctrl-C) stops the firmware now
        port.write(b"\r\x03")
        wait(lambda: b">>>" in board.console, what="the REPL")
        port.write(b"import machine\r\nmachine.WDT(0, 2000).deinit()\r\n")
        wait(lambda: b"AttributeError" in board.console, what="no deinit")
        time.sleep(3.0)  # a timer feeds it at the REPL: no reset
        port.write(b"\x04")  # a soft reset: the watchdog keeps running through it
        wait(lambda: SOFT in [c for _, c in board.resets], what="the soft reset")
        time.sleep(1.3)  # main.py runs again; once idle, the knock reaches the REPL
        n = len(board.console)
        port.write(b"\x03\x03")  # Ctrl-C twice, as a person at a terminal
        wait(lambda: b">>>" in board.console[n:], what="the REPL again")
        time.sleep(3.0)
        assert WDT not in [c for _, c in board.resets]
        port.write(b"import watchdog\r\nwatchdog.stop_feeding()\r\n")  # nobody feeds it now
        wait(lambda: WDT in [c for _, c in board.resets], 12.0, "the reset by the watchdog")
        port.close()


def test_ctrl_c_is_data_while_a_host_talks_and_interrupts_only_when_idle(tmp_path):
    # 2: the battery check turned Ctrl-C back on while a host was talking: a heartbeat holding a
    # 0x03 byte then interrupted the firmware
    root = make_root(tmp_path / "board", telemetry_hz=20)
    with VirtualBoard(root, battery_v=3.9) as board:
        port = serial.serial_for_url(board.device, baudrate=115200, timeout=0.02)
        dec = StreamDecoder()
        port.write(b"\x00" + encode("get_info", 0))
        acks = 0
        t0 = time.monotonic()
        seq = 1
        while time.monotonic() - t0 < 3.5:  # across three battery checks
            # host_ms 0x03030303: four Ctrl-C bytes in every frame
            port.write(encode("heartbeat", seq & 0xFF, host_ms=0x03030303))
            seq += 1
            acks += sum(m.name == "ack" for m in dec.feed(port.read(4096)))
            time.sleep(0.05)
        assert acks >= seq - 5, (acks, seq, console(board)[-300:])
        assert "KeyboardInterrupt" not in console(board)
        time.sleep(1.3)  # now idle, motors off: a frame with 0x03 bytes is still a frame
        port.write(encode("heartbeat", seq & 0xFF, host_ms=0x03030303))
        got = []
        t1 = time.monotonic()
        while time.monotonic() - t1 < 1.0 and not got:
            got = [m for m in dec.feed(port.read(4096)) if m.name == "ack"]
        assert got and "KeyboardInterrupt" not in console(board)
        time.sleep(1.3)  # idle again: a single Ctrl-C is data, the REPL's knock is not
        port.write(b"\x03")
        time.sleep(0.3)
        assert "KeyboardInterrupt" not in console(board)
        port.write(b"\x00\r\x03")
        wait(lambda: b"KeyboardInterrupt" in board.console, what="the interrupt")
        wait(lambda: b">>>" in board.console, what="the REPL")
        assert not any(board.energised())
        port.close()


def test_a_failing_imu_stops_the_motors_and_is_reported(tmp_path):
    # 3: imu.read() raising stopped the motors but told nobody
    with virtual_board(tmp_path, telemetry_hz=20) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.set_speeds([1.0, 0.5, 0.5])
        robot.hold(0.3)
        assert board.energised()[0]
        del board.i2c_devices[0x68]  # the IMU falls off the bus: OSError(ENODEV)
        robot.hold(0.5)
        codes = [f.fields()["code"] for f in robot.faults]
        assert schema.FAULT_IMU in codes and not any(board.energised())
        board.i2c_devices[0x68] = board.imu  # back on the bus: the firmware wakes it again
        for _ in range(30):
            robot.hold(0.1)
            if any("initialised again" in m.fields()["text"] for m in robot.logs):
                break
        assert any("initialised again" in m.fields()["text"] for m in robot.logs)
        whole = board.imu.read
        # a truncated data transfer: an IndexError, not OSError
        board.imu.read = lambda reg, n: b"\x01" if reg == 0x3B else whole(reg, n)
        robot.faults.clear()
        for _ in range(20):
            robot.hold(0.1)
            if schema.FAULT_TASK in [f.fields()["code"] for f in robot.faults]:
                break
        assert schema.FAULT_TASK in [f.fields()["code"] for f in robot.faults]
        assert any("imu task" in m.fields()["text"] for m in robot.logs)
        robot.port.close()


def test_a_gyro_beyond_the_telemetry_range_is_clamped_not_fatal(tmp_path):
    # 3: gyro values beyond int16 at full scale made the telemetry encoder raise
    import numpy as np

    with virtual_board(tmp_path, telemetry_hz=20) as board:
        board.imu.sample = lambda: (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1950.0]))
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.hold(0.6)
        robot.command(
            "set_config",
            telemetry_hz=20,
            kick_ms=200,
            kick_threshold=12 / 127,
            accel_range=0,
            gyro_range=3,
            link_timeout_ms=250,
        )
        robot.hold(0.6)
        assert robot.telemetry.fields()["gz"] == pytest.approx(32.767)
        robot.port.close()
        assert "Traceback" not in console(board)


@pytest.mark.parametrize(
    "name,message",
    [("x" * 33, "name must be 1 to 32 printable ASCII"), ("Strut-ü", "printable ASCII")],
)
def test_board_names_the_host_cannot_carry_are_refused_at_boot(tmp_path, name, message):
    root = make_root(tmp_path / "board")
    cfg = json.loads((root / "strut" / "config.json").read_text())
    cfg["name"] = name
    (root / "strut" / "config.json").write_text(json.dumps(cfg))
    from tensegrity.link.session import CommandRefused

    with VirtualBoard(root) as board:
        wait(lambda: b"cannot start" in board.console, what="the reason on the console")
        assert message in console(board)
        with pytest.raises(CommandRefused) as e:  # and told to a host on USB
            StrutRobot(board.device)
        assert message in str(e.value), e.value
        assert not any(board.energised())


def test_a_second_host_ends_the_first_hosts_gait(tmp_path):
    # 6: another program's heartbeats kept a gait running
    with virtual_board(tmp_path) as board:
        first = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        first.set_speeds([1.0, 1.0, 1.0])
        first.hold(0.3)
        assert all(board.energised())
        import socket

        other = socket.create_connection(("127.0.0.1", board.tcp_port))
        other.sendall(b"\x00" + encode("heartbeat", 77, host_ms=0))
        time.sleep(0.2)
        assert not any(board.energised())
        other.close()
        first.port.close()


def test_a_gait_ends_after_the_default_ttl_whatever_heartbeats_say(tmp_path):
    with virtual_board(tmp_path, default_ttl_ms=600) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.set_speeds([1.0, 1.0, 1.0])
        robot.hold(0.4)
        assert all(board.energised())
        robot.hold(0.5)
        assert not any(board.energised())
        robot.port.close()


def test_link_timeout_is_at_most_250_ms(tmp_path):
    # 6: set_config took 2000 ms while the docs promised 250 at most
    with virtual_board(tmp_path) as board:
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        with pytest.raises(Exception, match=r"must be in \[50, 250\]"):
            robot.command(
                "set_config",
                telemetry_hz=50,
                kick_ms=200,
                kick_threshold=12 / 127,
                accel_range=0,
                gyro_range=2,
                link_timeout_ms=2000,
            )
        # the same, as raw bytes the host encoder would not make: refused by the board
        seq = robot.sender.seq
        payload = (50).to_bytes(2, "little") + (200).to_bytes(2, "little") + bytes([12, 0, 2])
        robot.port.write(encode_packet(0x05, seq, payload + (2000).to_bytes(2, "little")))
        time.sleep(0.3)
        nacks = [m for m in robot._pump() if m.name == "nack"]
        assert [(m.fields()["acked_seq"], m.fields()["error"]) for m in nacks] == [
            (seq, schema.ERR_OUT_OF_RANGE)
        ]
        robot.port.close()


def test_calibration_at_session_start_keeps_a_still_robot_still(tmp_path):
    # 8: never calibrated, the gyro's datasheet offsets turned a still robot past the yaw limit
    import numpy as np

    with virtual_board(tmp_path, telemetry_hz=50) as board:
        board.imu.gyro_bias_dps = np.array([3.0, -4.0, 15.0])
        robot = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        robot.reset_odometry()
        robot.hold(2.0)
        drift = abs(robot.telemetry.fields()["yaw"])
        assert drift > 0.3  # 15 deg/s for 2 s: half a radian
        frames_before = robot.message_counts["telemetry"]
        robot.calibrate_imu(200)  # 1 s at 200 Hz; the board's loop goes on
        assert robot.message_counts["telemetry"] - frames_before >= 30
        robot.reset_odometry()
        robot.hold(2.0)
        assert abs(robot.telemetry.fields()["yaw"]) < 0.03
        robot.set_speeds([1.0, 1.0, 1.0])
        with pytest.raises(Exception, match="busy"):
            robot.calibrate_imu(100)
        robot.stop()
        robot.port.close()


def test_firmware_output_of_a_session_ends_with_the_stop(tmp_path):
    # the USB serial a board prints to: no traceback from the whole session above
    with virtual_board(tmp_path, tcp=False, telemetry_hz=0) as board:
        robot = StrutRobot(board.device)
        robot.set_speeds([0.9, 0.1, 0.9])
        robot.hold(0.5)
        robot.close()
        time.sleep(0.1)
        assert not any(board.energised())
    assert "Traceback" not in console(board)
