"""The real firmware app on the MicroPython unix port, reached over TCP by the host codec."""

import socket
import time

import pytest
from tensegrity.link.codec import StreamDecoder, encode, encode_packet

from tests.firmware.virtual import virtual_board
from tests.timing import scaled


@pytest.fixture
def board():
    with virtual_board() as vb:
        sock = socket.create_connection(("127.0.0.1", vb.tcp_port), timeout=5)
        sock.settimeout(0.05)
        yield sock
        sock.close()


def read_until(sock, dec, want, timeout_s=3.0):
    """Messages until one satisfies want(msg), or the deadline passes."""
    got = []
    deadline = time.monotonic() + scaled(timeout_s)
    while time.monotonic() < deadline:
        try:
            data = sock.recv(4096)
        except TimeoutError:
            continue
        for m in dec.feed(data):
            got.append(m)
            if want(m):
                return got
    raise AssertionError(f"not seen within {timeout_s} s; got {[m.name for m in got]}")


def test_commands_are_acked_and_motors_reported(board):
    dec = StreamDecoder()
    board.sendall(encode("get_info", 0))
    got = read_until(board, dec, lambda m: m.name == "ack")
    info = next(m for m in got if m.name == "info").fields()
    assert info["protocol"] == 1 and info["board"] == "virtual" and info["board_id"] == 42
    board.sendall(encode("set_speeds", 1, m1=1.0, m2=-0.5, m3=0.0, ttl_ms=0))
    read_until(board, dec, lambda m: m.name == "ack" and m.fields()["acked_seq"] == 1)
    # the authors' kick-start: full speed first (|0.5| is above 12/127), the target 200 ms later
    t = read_until(board, dec, lambda m: m.name == "telemetry" and m.fields()["m2"] > -0.9)
    kicked = [m.fields()["m2"] for m in t if m.name == "telemetry"]
    assert kicked and min(kicked) == -1.0
    assert t[-1].fields()["m2"] == pytest.approx(-0.5, abs=0.01)
    assert t[-1].fields()["m1"] == 1.0


def test_link_loss_stops_the_motors_and_reports_a_fault(board):
    dec = StreamDecoder()
    board.sendall(encode("set_speeds", 1, m1=1.0, m2=1.0, m3=1.0, ttl_ms=0))
    read_until(board, dec, lambda m: m.name == "ack")
    sent_quiet = time.monotonic()
    read_until(board, dec, lambda m: m.name == "fault" and m.fields()["code"] == 1)
    quiet_s = time.monotonic() - sent_quiet
    assert 0.2 < quiet_s < 1.0  # the 250-ms timeout, plus scheduling
    t = read_until(board, dec, lambda m: m.name == "telemetry")
    f = t[-1].fields()
    assert (f["m1"], f["m2"], f["m3"]) == (0, 0, 0) and f["watchdog"] == 1


def test_bad_command_is_nacked_and_nothing_moves(board):
    dec = StreamDecoder()
    payload = b"\x00\x80" + b"\x00" * 6  # m1 = -32768: out of range
    frame = encode_packet(0x01, 5, payload)
    board.sendall(frame)
    got = read_until(board, dec, lambda m: m.name == "nack")
    assert got[-1].fields()["error"] == 3
    t = read_until(board, dec, lambda m: m.name == "telemetry")
    assert t[-1].fields()["m1"] == 0
