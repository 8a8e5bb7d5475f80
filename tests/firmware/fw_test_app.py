# Under MicroPython: the board's command handling and safety rules, with a fake link and clock.
from time import ticks_add

import schema
from board_helpers import setup
from motors import FULL


def test_motors_start_stopped_and_nothing_is_sent_unasked():
    board, link, host, pwms = setup()
    assert all(p.duty_u16() == 0 for p in pwms) and not board.running()
    assert link.out == [b"\x00"]  # a delimiter only: it closes whatever boot text went before


def test_set_speeds_is_acked_and_drives_the_motors():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 5, (FULL, -FULL, 0, 0))
    board.poll(1010)
    assert host.read(link) == [("ack", 0, [5, 1])]
    assert board.motors.now == [FULL, -FULL, 0]
    assert pwms[0].duty_u16() == 65535 and pwms[3].duty_u16() == 65535


def test_link_loss_stops_the_motors_within_the_timeout_and_reports_it():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 1, (FULL, FULL, FULL, 0))
    board.poll(1000)
    host.read(link)
    # SPEC.md 4: off at most link_timeout_ms after the last acked command, early by less
    # than the 10 ms it allows (the check runs every poll)
    board.poll(1242)
    assert board.running()
    board.poll(1244)
    assert not board.running() and all(p.duty_u16() == 0 for p in pwms)
    got = host.read(link)
    assert got[0][0] == "fault" and got[0][2][0] == schema.FAULT_LINK_LOST
    assert board.link_losses == 1


def test_heartbeats_keep_the_motors_running():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))
    board.poll(1000)
    for k in range(10):
        link.inbox += host.frame(0x03, 2 + k, (k,))
        board.poll(1000 + 200 * (k + 1))
        assert board.running()
    board.poll(1000 + 200 * 10 + 251)
    assert not board.running()


def test_link_timeout_across_the_tick_wraparound():
    start = ticks_add(0, -100)  # the ticks wrap 100 ms after the command
    board, link, host, pwms = setup(start)
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))
    board.poll(start)
    board.poll(ticks_add(start, 200))
    assert board.running()
    board.poll(ticks_add(start, 251))
    assert not board.running()


def test_out_of_range_command_is_nacked_and_actuates_nothing():
    board, link, host, pwms = setup()
    # -32768 is outside -32767..32767: the codec refuses it
    frame = bytearray(host.frame(0x01, 9, (0, 0, 0, 0)))
    pkt = bytearray(host.enc.txpkt[:13])
    pkt[5], pkt[6] = 0x00, 0x80  # m1 = -32768
    from codec import _cobs_encode, _crc_put

    _crc_put(pkt, 9 + 4)
    out = bytearray(40)
    frame = out[: _cobs_encode(pkt, 17, out)]
    link.inbox += frame
    board.poll(1010)
    assert host.read(link) == [("nack", 0, [9, 1, schema.ERR_OUT_OF_RANGE])]
    assert not board.running() and all(p.duty_u16() == 0 for p in pwms)


def test_wrong_version_and_board_messages_are_nacked():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 3, (FULL, 0, 0, 0), version=2)
    link.inbox += host.frame(0x80, 4, (1, 1))  # an ack sent to the board
    board.poll(1010)
    got = host.read(link)
    assert got == [
        ("nack", 0, [3, 1, schema.ERR_VERSION]),
        ("nack", 1, [4, 0x80, schema.ERR_UNKNOWN_MSG]),
    ]
    assert not board.running()


def test_retries_are_reacked_not_reacted_and_old_frames_dropped():
    board, link, host, pwms = setup()
    go = host.frame(0x01, 10, (FULL, 0, 0, 0))
    stop = host.frame(0x02, 11)
    link.inbox += go + stop + stop + go  # a retried stop, then a stale go
    board.poll(1010)
    got = host.read(link)
    assert [g[0] for g in got] == ["ack", "ack", "ack"]
    assert [g[2][0] for g in got] == [10, 11, 11]
    assert not board.running()


def test_time_to_live_stops_the_motors():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 100))
    board.poll(1000)
    link.inbox += host.frame(0x03, 2, (0,))
    board.poll(1099)
    assert board.running()
    board.poll(1100)
    assert not board.running()


def test_telemetry_rounds_motor_speeds_as_the_spec_says():
    # SPEC.md 5: round(r * 127 / 32767), halves away from zero; flooring gave -26 for -0.2
    board, link, host, pwms = setup()
    raw = int(-0.2 * 32767)  # -6553, as the host encodes -0.2
    link.inbox += host.frame(0x01, 1, (raw, 16384, 32767, 0))
    board.poll(1000)
    host.read(link)
    board.telemetry(1001)
    ((name, _, vals),) = host.read(link)
    assert name == "telemetry" and vals[12:15] == [-25, 64, 127], vals[12:15]
    from app import _to_127

    for r in range(-32767, 32768, 7):
        exact = abs(r) * 127 / 32767
        want = int(exact + 0.5) if abs(exact - int(exact) - 0.5) > 1e-9 else int(exact) + 1
        assert _to_127(r) == (-want if r < 0 else want), r


def test_one_poll_reads_a_bounded_amount_whatever_the_host_sends():
    # a host flooding valid frames starved telemetry: poll read all that came
    board, link, host, pwms = setup()
    for k in range(60):
        link.inbox += host.frame(0x03, k & 0xFF, (k,))
    before = len(link.inbox)
    board.poll(1001)
    assert 0 < before - len(link.inbox) <= 128
