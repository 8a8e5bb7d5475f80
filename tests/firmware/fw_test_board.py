# Under MicroPython: the board's session, telemetry, tasks and battery rules, with a fake link
# and clock (the command rules are in fw_test_app.py: one module each fits a small heap).
import gc

import schema
from board_helpers import setup
from links import Link
from motors import FULL


def test_get_info():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x04, 1)
    board.poll(1010)
    got = host.read(link)
    assert got[0][0] == "info" and got[0][2][:5] == [1, 0, 1, 0, 3]
    assert got[1][0] == "identity" and got[1][2][0] == schema.PROTOCOL_MINOR
    assert got[1][2][2:4] == [0, 0]  # no key: unsigned, nothing refused
    assert got[2] == ("ack", 2, [1, 4])


def test_telemetry_allocates_nothing_per_frame():
    board, link, host, pwms = setup()

    class Null(Link):
        def readinto(self, buf):
            return None

        def write(self, buf, n):
            pass

    board.link = Null()
    for k in range(20):
        board.telemetry(1000 + k)
    gc.collect()
    a = gc.mem_alloc()
    for k in range(200):
        board.telemetry(2000 + k)
        board.poll(2000 + k)
    assert gc.mem_alloc() - a == 0, gc.mem_alloc() - a


def test_run_stops_the_motors_when_its_tasks_end():
    import asyncio

    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 1, (FULL, FULL, FULL, 0))

    async def main():
        task = asyncio.create_task(__import__("tasks").run(board))
        await asyncio.sleep_ms(400)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass

    asyncio.run(main())
    # the link went quiet after the one command: stopped by the link-loss rule, then by run()
    assert not board.running() and board.link_losses == 1


def test_the_battery_is_rounded_as_the_spec_rounds_physical_values():
    # SPEC.md 5: round(x * 50), halves away from zero: 3.91 V is 196, not 195 (truncated)
    # and exactly at the ulp below a half: 0.009999999999999998 V x 50 is 0.49999999999999994
    # (0 by lround; floor(x + 0.5) says 1), on a port whose floats are doubles
    cases = [(3.91, 196), (3.93, 197), (3.7, 185), (0.0, 0), (0.01, 1)]
    if 0.009999999999999998 * 50 < 0.5:
        cases.append((0.009999999999999998, 0))
    for volts, raw in cases:
        board, link, host, pwms = setup()
        board.battery = lambda: volts
        board.poll(2000)
        board.telemetry(2001)
        t = [g for g in host.read(link) if g[0] == "telemetry"][-1]
        assert t[2][15] == raw, (volts, t[2][15])


def test_low_battery_stops_the_motors_and_refuses_to_start_them():
    volts = [4.0]
    board, link, host, pwms = setup()
    board.battery = lambda: volts[0]
    board.low_battery_v = 3.3
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))
    board.poll(2000)
    assert board.running()
    host.read(link)
    volts[0] = 3.1
    link.inbox += host.frame(0x03, 2, (0,))
    board.poll(3000)
    assert not board.running()
    faults = [g[2] for g in host.read(link) if g[0] == "fault"]
    assert len(faults) == 1 and faults[0][0] == schema.FAULT_LOW_BATTERY
    assert 3090 <= faults[0][2] <= 3100  # detail: the battery in mV
    link.inbox += host.frame(0x01, 3, (FULL, 0, 0, 0))
    board.poll(3010)
    assert [g[2] for g in host.read(link)] == [[3, 1, schema.ERR_FAULTED]]
    assert not board.running()


def test_get_info_opens_a_new_session_whatever_its_seq():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 200, (FULL, 0, 0, 0))
    board.poll(1000)
    host.read(link)
    # a new host starts at seq 0, which is "older" than 200: its get_info is still answered
    link.inbox += host.frame(0x04, 0) + host.frame(0x02, 1)
    board.poll(1010)
    got = host.read(link)
    assert [g[0] for g in got] == ["info", "identity", "ack", "ack"] and not board.running()
