"""The strut-board client against the real firmware on the MicroPython unix port (socket://)."""

import socket
import threading

import pytest
from tensegrity.link.codec import StreamDecoder, encode
from tensegrity.link.session import CommandRefused, LinkTimeout
from tensegrity.robots import stopping
from tensegrity.robots.strut import ProtocolMismatch, StrutRobot

from tests.firmware.virtual import free_port, virtual_board


@pytest.fixture
def robot():
    with virtual_board() as board:
        r = StrutRobot(f"socket://127.0.0.1:{board.tcp_port}")
        yield r
        r.port.close()


def motors(robot, seconds=0.3):
    """The motor speeds the board reports, after `seconds` of telemetry."""
    robot.telemetry = None
    robot.hold(seconds)
    f = robot.telemetry.fields()
    return (f["m1"], f["m2"], f["m3"])


def test_connect_checks_the_info(robot):
    assert robot.info["protocol"] == 1 and robot.info["board"] == "virtual"
    assert robot.info["n_motors"] == 3


def test_gait_runs_with_heartbeats_past_the_link_timeout(robot):
    robot.set_speeds([1.0, 0.0, 0.5])
    m = motors(robot, 0.6)  # longer than the board's 250-ms link timeout
    assert m == pytest.approx((1.0, -1.0, 0.0), abs=0.01)
    assert robot.faults == []


def test_stopping_context_stops_the_motors_on_an_exception(robot):
    with pytest.raises(RuntimeError):
        with stopping(robot):
            robot.set_speeds([0.0, 1.0, 0.0])
            raise RuntimeError("tracker lost")
    assert motors(robot) == (0, 0, 0)


def test_bad_speeds_are_refused_before_anything_is_sent(robot):
    sent = robot.sender.seq
    for bad in ([0.5, 0.5], [0.5, 1.2, 0.5], [float("nan"), 0.5, 0.5]):
        with pytest.raises(ValueError, match="speeds must"):
            robot.set_speeds(bad)
    assert robot.sender.seq == sent


def _fake_board(answer_protocol=None, answer_nack=False, then=b""):
    """A TCP peer that answers get_info with a chosen protocol version, or nacks, or is silent;
    `then`: what it sends after its answer."""
    server = socket.socket()
    server.bind(("127.0.0.1", free_port()))
    server.listen(1)

    sent = []  # `then` goes once, after the first get_info's answer

    def serve():
        conn, _ = server.accept()
        dec = StreamDecoder()
        conn.settimeout(2)
        try:
            while True:
                data = conn.recv(4096)
                if not data:
                    return
                for m in dec.feed(data):
                    if answer_nack:
                        conn.sendall(encode("nack", 0, acked_seq=m.seq, acked_id=m.msg_id, error=6))
                    elif answer_protocol is not None:
                        conn.sendall(
                            encode(
                                "info",
                                0,
                                protocol=answer_protocol,
                                fw_major=9,
                                fw_minor=0,
                                fw_patch=0,
                                n_motors=3,
                                board_id=1,
                                board="old",
                            )
                        )
                        conn.sendall(encode("ack", 1, acked_seq=m.seq, acked_id=m.msg_id))
                        conn.sendall(then if m.name == "get_info" and not sent else b"")
                        sent.append(m.name == "get_info")
        except OSError:
            return
        finally:
            conn.close()

    threading.Thread(target=serve, daemon=True).start()
    return server


def test_protocol_mismatch_is_a_clear_error():
    server = _fake_board(answer_protocol=2)
    with pytest.raises(ProtocolMismatch, match="speaks version 2, this host speaks 1"):
        StrutRobot(f"socket://127.0.0.1:{server.getsockname()[1]}")
    server.close()


def test_a_silent_board_times_out_after_the_retries():
    server = _fake_board()
    with pytest.raises(LinkTimeout, match="no answer from a strut board"):
        StrutRobot(f"socket://127.0.0.1:{server.getsockname()[1]}", ack_timeout_s=0.02)
    server.close()


def test_a_refused_command_raises_with_the_reason():
    server = _fake_board(answer_nack=True)
    with pytest.raises(CommandRefused, match="busy"):
        StrutRobot(f"socket://127.0.0.1:{server.getsockname()[1]}")
    server.close()


def test_unknown_port_is_a_clear_error():
    from tensegrity.link.session import LinkError

    with pytest.raises(LinkError, match="no serial port /dev/nonexistent: is the board plugged in"):
        StrutRobot("/dev/nonexistent")


def test_the_boards_seq_gaps_are_lost_frames_and_a_command_from_it_is_ignored():
    # SPEC.md 3 and 4: every valid frame is handled whatever its seq; gaps of 1..127 are lost
    # frames, a duplicate or an older seq none; a host-to-board id from the board is unknown
    def log(seq, text):
        return encode("log", seq, level=1, text=text)

    then = log(2, "a") + log(5, "b") + log(5, "dup") + log(3, "old") + log(6, "c")
    then += encode("set_speeds", 7, m1=1, m2=1, m3=1, ttl_ms=0)
    server = _fake_board(answer_protocol=1, then=then)
    robot = StrutRobot(f"socket://127.0.0.1:{server.getsockname()[1]}")
    try:
        robot.hold(0.2)
        assert [m.tail for m in robot.logs] == ["a", "b", "dup", "old", "c"]
        assert robot.lost_frames == 2  # seqs 3 and 4, between 2 and 5
        assert "set_speeds" not in robot.message_counts
        assert robot.decoder.counters["unknown"] == 1
    finally:
        robot.port.close()
        server.close()


def test_the_ack_timeout_includes_the_frames_time_on_a_slow_serial_wire(tmp_path):
    with virtual_board(tmp_path, tcp=False) as board:
        robot = StrutRobot(board.device, baudrate=9600)
        try:
            # a signed set_speeds and its ack, 47 bytes of 10 bits at 9600 baud: 49 ms more
            assert robot.sender.ack_timeout_s == pytest.approx(0.1 + 47 * 10 / 9600)
        finally:
            robot.port.close()
