# Under MicroPython: signed commands (protocol/SPEC.md 7) on a board with a key.
import os
from time import ticks_us

from auth import RESERVE, RESERVE_FIRST, Auth, Floor
from board_helpers import poll_all, setup
from motors import FULL

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _remove(path):
    for p in (path, path + ".b"):
        try:
            os.remove(p)
        except OSError:
            pass


def floor_file():
    return "/tmp/fw_test_auth_%d.ctr" % ticks_us()


def keyed(path=None):
    board, link, host, pwms = setup()
    board.auth = Auth(KEY, path or floor_file())
    return board, link, host, pwms


def names(got):
    return [g[0] for g in got]


def test_unsigned_commands_are_refused_and_move_nothing():
    board, link, host, pwms = keyed()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))
    poll_all(board, link, 1000)
    got = host.read(link)
    assert names(got) == ["nack", "fault"] and got[0][2] == [1, 1, 9]
    assert got[1][2][0] == 8 and got[1][2][2] == 1  # fault 8, one refused so far
    assert not board.running() and board.auth.refused == 1


def test_signed_commands_are_acted_on():
    board, link, host, pwms = keyed()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0), key=KEY)
    poll_all(board, link, 1000)
    assert names(host.read(link)) == ["ack"] and board.running()


def test_wrongly_signed_and_replayed_commands_are_refused():
    board, link, host, pwms = keyed()
    good = host.frame(0x01, 1, (FULL, 0, 0, 0), key=KEY)
    link.inbox += good
    poll_all(board, link, 1000)
    board.stop()
    link.inbox += good  # replayed as it was
    link.inbox += host.frame(0x01, 2, (FULL, 0, 0, 0), key=OTHER)  # another key
    link.inbox += host.frame(0x01, 3, (FULL, 0, 0, 0), key=KEY, counter=host.counter - 5)
    poll_all(board, link, 1010)
    got = host.read(link)
    assert names(got) == ["ack", "nack", "fault", "nack", "nack"], got
    assert [g[2][2] for g in got if g[0] == "nack"] == [9, 9, 9] and not board.running()
    assert board.auth.refused == 3


def test_a_retry_is_signed_anew_and_answered_again():
    board, link, host, pwms = keyed()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0), key=KEY)
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0), key=KEY)  # same seq, fresh counter
    poll_all(board, link, 1000)
    got = host.read(link)
    assert names(got) == ["ack", "ack"] and [g[2] for g in got] == [[1, 1], [1, 1]]


def test_unsigned_get_info_says_who_the_board_is_but_opens_no_session():
    board, link, host, pwms = keyed()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0), key=KEY)
    poll_all(board, link, 1000)
    host.read(link)
    link.inbox += host.frame(0x04, 0) + host.frame(0x02, 7)  # a stranger: get_info, stop
    poll_all(board, link, 1010)
    got = host.read(link)
    assert names(got) == ["info", "identity", "nack", "fault", "nack"], got
    assert host.dec.big == board.auth.highest()  # the floor a host must exceed
    assert got[1][2][2] == 1  # identity: signing on
    assert board.running()  # neither the stranger's get_info nor its stop took the gait


def test_refusals_are_reported_at_most_once_a_second():
    board, link, host, pwms = keyed()
    for i in range(50):
        link.inbox += host.frame(0x03, i, (0,))
    poll_all(board, link, 1000)
    poll_all(board, link, 1500)
    got = host.read(link)
    assert names(got).count("nack") == 50 and names(got).count("fault") == 1
    link.inbox += host.frame(0x03, 60, (0,))
    poll_all(board, link, 2001)
    got = host.read(link)
    assert names(got) == ["nack", "fault"] and got[1][2][2] == 51


def test_a_reboot_does_not_reopen_the_replay_window():
    path = floor_file()
    board, link, host, pwms = keyed(path)
    frames = [host.frame(0x03, 1 + i, (i,), key=KEY) for i in range(5)]
    link.inbox += b"".join(frames)
    poll_all(board, link, 1000)
    assert names(host.read(link)) == ["ack"] * 5
    assert Floor(path).read() >= host.counter  # written ahead, before acting
    board2, link2, host2, pwms2 = setup()  # the same board after a reset
    board2.auth = Auth(KEY, path)
    link2.inbox += b"".join(frames)
    poll_all(board2, link2, 1000)
    got = host2.read(link2)
    assert names(got) == ["nack", "fault"] + ["nack"] * 4
    # a host that learns the floor from identity signs above it and is taken
    floor = board2.auth.highest()
    assert floor >= host.counter + RESERVE_FIRST - 10
    link2.inbox += host2.frame(0x03, 9, (0,), key=KEY, counter=floor + 1)
    poll_all(board2, link2, 1100)
    assert names(host2.read(link2)) == ["ack"]
    _remove(path)


def test_the_floor_is_written_a_few_times_a_boot_then_once_per_reserve():
    path = floor_file()
    board, link, host, pwms = keyed(path)
    writes = []
    write = board.auth._write_floor
    board.auth._write_floor = lambda v: (writes.append(v), write(v))
    step = 1 << 22  # 42 s of a host's clock between commands: 2000 of them span 23 hours
    for i in range(2000):
        c = 1000 + step * i
        link.inbox += host.frame(0x03, (1 + i) & 0xFF, (i,), key=KEY, counter=c)
        poll_all(board, link, 1000 + i)
        assert host.read(link)[-1][0] == "ack"
        assert writes and writes[-1] >= c  # written ahead (covering c), before acting
    assert writes[0] == 1000 + RESERVE_FIRST  # the first reservation after a boot is small
    doublings = 0
    while RESERVE_FIRST << doublings < RESERVE:
        doublings += 1
    assert len(writes) <= doublings + 1 + 2000 * step // RESERVE + 1
    assert writes[-1] - writes[-2] >= RESERVE  # long runs: once per RESERVE
    _remove(path)


def test_a_thousand_reboots_leave_the_floor_within_the_hosts_reach():
    # a loose battery: the board reboots 1000 times, one signed command each, and the host's
    # clock does not move at all between them (the worst case: a real reboot takes seconds);
    # the host counts on from the floor identity gives it. Every replay of a command taken
    # before a reboot is refused, and the floor stays within the 2**32 (12 h) a host jumps
    path = floor_file()
    clock = 5000
    last_frame = None
    counter = clock
    for i in range(1000):
        board, link, host, pwms = setup()
        board.auth = Auth(KEY, path)  # the board after a reset: only the flash is left
        if last_frame is not None:
            link.inbox += last_frame  # the previous boot's command, replayed
            poll_all(board, link, 1000)
            got = host.read(link)
            assert got[0][0] == "nack" and got[0][2][2] == 9, got
        counter = max(clock, board.auth.highest()) + 1  # the host's next counter
        last_frame = host.frame(0x03, 7, (i,), key=KEY, counter=counter)
        link.inbox += last_frame
        poll_all(board, link, 3000)
        got = host.read(link)
        assert got[-1][0] == "ack", got
    assert counter - clock < 1 << 32
    assert counter - clock <= 1000 * (RESERVE_FIRST + 1)
    _remove(path)


def test_the_counter_does_not_wrap():
    board, link, host, pwms = keyed()
    top = (1 << 48) - 1
    link.inbox += host.frame(0x03, 1, (0,), key=KEY, counter=top)
    link.inbox += host.frame(0x03, 2, (0,), key=KEY, counter=0)  # 48 bits wrapped: refused
    link.inbox += host.frame(0x03, 3, (0,), key=KEY, counter=1)
    poll_all(board, link, 1000)
    got = host.read(link)
    assert names(got) == ["ack", "nack", "fault", "nack"], got
    assert board.auth.reserved == top


def test_links_are_tracked_apart_and_a_forgotten_one_raises_the_floor():
    board, link, host, pwms = keyed()
    for lid in range(9):  # one more link than the board tracks
        link.inbox += host.frame(0x03, 1 + lid, (0,), key=KEY, link=lid, counter=5000 + lid)
    poll_all(board, link, 1000)
    assert names(host.read(link)) == ["ack"] * 9
    assert board.auth.floor == 5000  # link 0, the quietest, was forgotten
    link.inbox += host.frame(0x03, 20, (0,), key=KEY, link=0, counter=4999)
    link.inbox += host.frame(0x03, 21, (0,), key=KEY, link=3, counter=5001)  # its own last: old
    poll_all(board, link, 1010)
    assert names(host.read(link))[:2] == ["nack", "fault"]


def test_malformed_frames_are_still_nacked_for_what_they_are():
    board, link, host, pwms = keyed()
    # m1 = -32768, out of range, in a frame signed with the right key
    link.inbox += host.frame(0x01, 1, (0, 0, 0, 0), key=KEY, patch={5: 0x00, 6: 0x80})
    poll_all(board, link, 1000)
    got = host.read(link)
    assert names(got) == ["nack"] and got[0][2][2] == 3
