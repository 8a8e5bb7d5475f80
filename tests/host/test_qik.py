"""The Qik backend against a simulated Qik 2s9v1 pair on a pseudo-terminal: exact bytes."""

import time

import pytest
from tensegrity.robots import stopping
from tensegrity.robots.qik import (
    QikConfig,
    QikError,
    QikMotor,
    QikRobot,
    speed_byte,
    timeout_parameter,
)

from tests.timing import scaled

from .fake_qik import FORMAT_ERROR, FakeQik


@pytest.fixture
def qik():
    fake = FakeQik()
    yield fake
    fake.close()


def settle(fake, n_packets, timeout_s=2.0):
    deadline = time.monotonic() + scaled(timeout_s)
    while len(fake.packets) < n_packets and time.monotonic() < deadline:
        time.sleep(0.005)
    return fake.packets


def robot(fake, **kw):
    return QikRobot(QikConfig(port=fake.device_path, **kw))


def test_connect_detects_baud_sets_the_serial_timeout_and_stops(qik):
    r = robot(qik, timeout_s=0.5)
    packets = settle(qik, 5)
    assert qik.wire[0] == 0xAA and qik.baud_detected
    assert packets[:2] == [
        bytes([0xAA, 0, 0x04, 3, 0x02, 0x55, 0x2A]),
        bytes([0xAA, 1, 0x04, 3, 0x02, 0x55, 0x2A]),
    ]
    assert packets[2:5] == [
        bytes([0xAA, 0, 0x08, 0]),
        bytes([0xAA, 0, 0x0C, 0]),
        bytes([0xAA, 1, 0x08, 0]),
    ]
    assert qik.devices[0]["params"][3] == 0x02
    r.close()


def test_exact_bytes_for_each_speed_and_direction(qik):
    r = robot(qik, kick_ms=0)
    settle(qik, 5)
    r.set_speeds([1.0, 0.0, 0.5])
    packets = settle(qik, 8)[5:8]
    assert packets == [
        bytes([0xAA, 0, 0x08, 127]),
        bytes([0xAA, 0, 0x0E, 127]),
        bytes([0xAA, 1, 0x08, 0]),
    ]
    assert (qik.devices[0]["m0"], qik.devices[0]["m1"], qik.devices[1]["m0"]) == (127, -127, 0)
    r.set_speeds([0.25, 0.75, 0.1])
    packets = settle(qik, 11)[8:11]
    assert packets == [
        bytes([0xAA, 0, 0x0A, 64]),
        bytes([0xAA, 0, 0x0C, 64]),
        bytes([0xAA, 1, 0x0A, 102]),
    ]
    r.close()


def test_motor_mapping_and_signs_come_from_the_config(qik):
    motors = (QikMotor(1, 1, -1), QikMotor(0, 0), QikMotor(1, 0))
    r = robot(qik, kick_ms=0, motors=motors)
    settle(qik, 5)
    r.set_speeds([1.0, 1.0, 1.0])
    assert settle(qik, 8)[5:8] == [
        bytes([0xAA, 1, 0x0E, 127]),
        bytes([0xAA, 0, 0x08, 127]),
        bytes([0xAA, 1, 0x08, 127]),
    ]
    r.close()


def test_kick_start_is_the_authors_spinup(qik):
    # tensegrity-controller.hpp, spinup_motor: every motor above 12 of 127 at full speed, a
    # 200-ms wait, then all three targets
    r = robot(qik, kick_ms=50)
    settle(qik, 5)
    r.set_speeds([0.55, 0.5 - 6 / 254, 0.2])  # +13 (kicked), -6 (not), -76 (kicked)
    packets = settle(qik, 11)[5:11]
    assert packets == [
        bytes([0xAA, 0, 0x08, 127]),
        bytes([0xAA, 0, 0x0E, 6]),
        bytes([0xAA, 1, 0x0A, 127]),
        bytes([0xAA, 0, 0x08, 13]),
        bytes([0xAA, 0, 0x0E, 6]),
        bytes([0xAA, 1, 0x0A, 76]),
    ]
    r.close()
    with pytest.raises(ValueError, match="kick_threshold must be an integer in 0..127"):
        QikConfig(port="x", kick_threshold=0.3)


def test_hold_resends_within_the_timeout(qik):
    r = robot(qik, kick_ms=0, timeout_s=0.3, heartbeat_s=0.05)
    settle(qik, 5)
    r.set_speeds([1.0, 1.0, 1.0])
    r.hold(0.3)
    assert len(settle(qik, 8)) >= 8 + 3 * 4
    assert qik.devices[0]["m0"] == 127
    r.close()


@pytest.mark.parametrize("exc", [RuntimeError("tracker lost"), KeyboardInterrupt()])
def test_every_exit_path_ends_with_stop_bytes(qik, exc):
    r = robot(qik, kick_ms=0)
    with pytest.raises(type(exc)):
        with stopping(r):
            r.set_speeds([1.0, 0.0, 1.0])
            raise exc
    packets = settle(qik, 11)
    assert packets[-3:] == [
        bytes([0xAA, 0, 0x08, 0]),
        bytes([0xAA, 0, 0x0C, 0]),
        bytes([0xAA, 1, 0x08, 0]),
    ]
    assert all(s["m0"] == 0 and s["m1"] == 0 for s in qik.devices.values())
    r.close()


def test_error_byte_is_read_and_decoded(qik):
    r = robot(qik)
    settle(qik, 5)
    assert r.errors() == {0: [], 1: []}
    import os

    # a data byte over 127: device 0's packet is cut short, and 0x90 is no command for anyone
    os.write(qik.slave, bytes([0xAA, 0, 0x08, 0x90]))
    time.sleep(0.05)
    assert qik.devices[0]["error"] & FORMAT_ERROR
    assert r.errors() == {0: ["format error"], 1: ["format error"]}
    assert r.errors() == {0: [], 1: []}  # reading clears them
    r.close()


def test_timeout_parameter_and_speed_mapping():
    assert timeout_parameter(0.5) == 0x02  # 0.524 s
    assert timeout_parameter(0.262) == 0x01
    v = timeout_parameter(10.0)
    x, y = v & 0x0F, v >> 4
    assert 0.262 * x * 2**y >= 10.0 and 0.262 * x * 2**y < 10.0 * 1.15
    assert (speed_byte(0.0), speed_byte(0.5), speed_byte(1.0)) == (-127, 0, 127)


def test_bad_configs_name_what_is_wrong():
    with pytest.raises(ValueError, match="baud must be in 1200..38400"):
        QikConfig(port="x", baud=115200)
    with pytest.raises(ValueError, match="used twice"):
        QikConfig(port="x", motors=(QikMotor(0, 0), QikMotor(0, 0), QikMotor(1, 0)))
    with pytest.raises(ValueError, match="motors\\[1\\]"):
        QikConfig(port="x", motors=(QikMotor(0, 0), QikMotor(0, 2), QikMotor(1, 0)))


def test_silent_controllers_are_an_error():
    fake = FakeQik(devices=())
    with pytest.raises(QikError, match="did not answer"):
        QikRobot(QikConfig(port=fake.device_path))
    fake.close()


def test_bad_speeds_send_nothing(qik):
    r = robot(qik)
    n = len(settle(qik, 5))
    with pytest.raises(ValueError, match="speeds must"):
        r.set_speeds([0.5, 1.5, 0.5])
    time.sleep(0.05)
    assert len(qik.packets) == n
    r.close()


def test_scan_finds_the_controllers_and_set_id_renames_a_new_one():
    from tensegrity.robots.qik import scan, set_device_id

    fake = FakeQik(devices=(9,))  # a new 2s9v1
    try:
        assert scan(fake.device_path, ids=range(16)) == {9: "2"}
        cycled = []

        def power_cycle():
            cycled.append(1)
            fake.power_cycle()

        set_device_id(fake.device_path, 1, old_id=9, power_cycle=power_cycle)
        assert cycled == [1]  # the new id is answered after the next start-up
        assert scan(fake.device_path, ids=range(16)) == {1: "2"}
        with pytest.raises(QikError, match="no controller with id 9 answered"):
            set_device_id(fake.device_path, 2, old_id=9)
        # the compact protocol: every controller on the line obeys
        set_device_id(fake.device_path, 0, power_cycle=fake.power_cycle)
        assert scan(fake.device_path, ids=range(16)) == {0: "2"}
    finally:
        fake.close()


def test_a_malformed_set_parameter_gets_no_answer_and_a_format_error():
    fake = FakeQik(devices=(0,))
    try:
        import serial

        port = serial.serial_for_url(fake.device_path, baudrate=19200, timeout=0.2)
        port.write(bytes([0xAA]))
        port.write(bytes([0xAA, 0, 0x04, 0, 5, 0x55, 0x2B]))  # a bad format byte
        assert port.read(1) == b""
        port.write(bytes([0xAA, 0, 0x04, 7, 5, 0x55, 0x2A]))  # no parameter 7
        assert port.read(1) == b"\x01"
        port.write(bytes([0xAA, 0, 0x04, 1, 9, 0x55, 0x2A]))  # PWM parameter 9: bad value
        assert port.read(1) == b"\x02"
        port.write(bytes([0xAA, 0, 0x02]))
        assert port.read(1)[0] & FORMAT_ERROR
        assert fake.devices[0]["params"][0] == 0
        port.close()
    finally:
        fake.close()


def test_qik_commands_find_and_rename_a_new_controller():
    import subprocess
    import sys

    fake = FakeQik(devices=(9,))
    try:
        p = subprocess.run(
            [sys.executable, "-m", "tensegrity", "qik", "scan", "--port", fake.device_path],
            capture_output=True,
            text=True,
            timeout=scaled(60),
        )
        assert p.returncode == 0 and "device id 9: firmware version 2" in p.stdout
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tensegrity",
                "qik",
                "set-id",
                "--port",
                fake.device_path,
                "--id",
                "0",
                "--from",
                "9",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        prompt = b""
        while b"then press Enter" not in prompt:  # the operator waits for the question
            chunk = proc.stdout.read1(100)
            assert chunk, proc.stderr.read()
            prompt += chunk
        fake.power_cycle()  # switches it off and on, then presses Enter
        out, err = proc.communicate(b"\n", timeout=scaled(60))
        assert proc.returncode == 0, err
        assert b"answers to device id 0" in out
    finally:
        fake.close()
