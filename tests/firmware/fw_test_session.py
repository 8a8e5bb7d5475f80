# Under MicroPython: sessions, time-to-live, calibration, the supervisor, clamping, allocation.

import schema
from app import Board
from board_helpers import FakeLink, Host, setup
from fakes import FakePWM
from motors import DRV8833, FULL, Motors


def test_a_new_session_stops_the_previous_hosts_gait():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))
    board.poll(1000)
    assert board.running()
    link.session = True  # another host connected (a new TCP connection)
    link.inbox += host.frame(0x03, 2, (0,))
    board.poll(1010)
    assert not board.running()


def test_get_info_from_a_second_program_stops_the_gait_and_config_changes():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x05, 1, (10, 0, 0, 0, 0, 100)) + host.frame(0x01, 2, (FULL, 0, 0, 0))
    board.poll(1000)
    assert board.running() and board.link_timeout_ms == 100 and board.telemetry_hz == 10
    link.inbox += host.frame(0x04, 0)  # a second program opens its session
    board.poll(1010)
    assert not board.running()
    assert board.link_timeout_ms == 250 and board.telemetry_hz == 50  # back to the config's


def test_a_gait_without_ttl_still_ends_after_the_default_ttl():
    board, link, host, pwms = setup()
    board.default_ttl_ms = 1000
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))  # ttl_ms 0
    board.poll(1000)
    for k in range(1, 10):  # heartbeats every 100 ms cannot keep it alive past its ttl
        link.inbox += host.frame(0x03, 1 + k, (k,))
        board.poll(1000 + 100 * k)
    assert board.running()
    link.inbox += host.frame(0x03, 20, (0,))
    board.poll(2000)
    assert not board.running()


class FakeImu:
    def __init__(self):
        self.calibrating = False
        self.left = 0
        self.ranges = None

    def start_calibration(self, samples):
        self.left = samples
        self.calibrating = True

    def read(self):
        if self.left:
            self.left -= 1
            self.calibrating = self.left > 0

    def set_ranges(self, a, g):
        self.ranges = (a, g)

    def init(self):
        pass

    def accel_mg(self, k):
        return 0

    def gyro_mrad_s(self, k):
        return 40000  # beyond the telemetry's int16: clamped, never refused


def test_calibration_answers_when_done_without_blocking_the_loop():
    board, link, host, pwms = setup()
    board.imu = FakeImu()
    link.inbox += host.frame(0x06, 1, (3,))
    board.poll(1000)
    assert host.read(link) == []  # not answered yet
    link.inbox += host.frame(0x06, 1, (3,))  # the host's retry while it runs: no answer either
    board.poll(1010)
    assert host.read(link) == []
    link.inbox += host.frame(0x01, 2, (FULL, 0, 0, 0))  # no gait while calibrating
    board.poll(1020)
    assert host.read(link) == [("nack", 0, [2, 1, schema.ERR_BUSY])] and not board.running()
    for _ in range(3):
        board.imu_step(5000)
    assert host.read(link) == [("ack", 1, [1, 6])]


def test_calibration_is_refused_while_the_motors_run():
    board, link, host, pwms = setup()
    board.imu = FakeImu()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0)) + host.frame(0x06, 2, (100,))
    board.poll(1000)
    got = host.read(link)
    assert got[-1] == ("nack", 1, [2, 6, schema.ERR_BUSY]) and not board.imu.calibrating


def test_telemetry_clamps_out_of_range_values():
    board, link, host, pwms = setup()
    board.imu = FakeImu()
    board.imu_step(5000)
    host.read(link)
    board.telemetry(1000)
    t = host.read(link)[0]
    assert t[0] == "telemetry" and t[2][4] == 32767 and t[2][6] == 32767
    assert board.codec.clamped == 3


def test_telemetry_never_gives_an_old_imu_sample_for_a_new_one():
    board, link, host, pwms = setup()
    board.imu = FakeImu()
    none = [schema.NO_READING] * 6

    def imu_fields():
        board.telemetry(1000)
        return host.read(link)[-1][2][1:7]

    assert imu_fields() == none  # nothing read yet
    board.imu_step(5000)
    assert imu_fields() == [0, 0, 0, 32767, 32767, 32767]
    board.imu_failed(OSError(19))
    assert imu_fields() == none  # lost: not its last sample again
    board.imu_recover()
    assert imu_fields() == none  # woken, but no sample yet
    board.imu_step(5000)
    assert imu_fields()[0] == 0
    board.task_failed(1, IndexError("truncated"))
    assert imu_fields() == none
    board.task_failed(2, ValueError("telemetry"))  # another task's failure leaves the IMU's
    board.imu_step(5000)
    assert imu_fields()[0] == 0


def test_the_reset_cause_is_reported_to_the_first_session():
    pwms = [FakePWM() for _ in range(6)]
    motors = Motors([DRV8833(pwms[2 * i], pwms[2 * i + 1]) for i in range(3)], kick_ms=0)
    link = FakeLink()
    board = Board(link, motors, boot_fault=(schema.FAULT_WATCHDOG_RESET, 0))
    host = Host()
    link.inbox += host.frame(0x04, 0)
    board.poll(10)
    got = host.read(link)
    assert [g[0] for g in got] == ["info", "identity", "ack", "fault"]
    assert got[3][2][0] == schema.FAULT_WATCHDOG_RESET
    link.inbox += host.frame(0x04, 0)
    board.poll(20)
    assert [g[0] for g in host.read(link)] == ["info", "identity", "ack"]  # once


def test_a_link_loss_is_told_to_the_next_session_too():
    board, link, host, pwms = setup()
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))
    board.poll(1000)
    board.poll(1300)  # the host went quiet: stopped, fault sent into the void
    host.read(link)
    link.inbox += host.frame(0x04, 0)  # the host comes back
    board.poll(2000)
    got = host.read(link)
    assert [g[0] for g in got] == ["info", "identity", "ack", "fault"]
    # board_ms: 300 ms after the firmware's first poll, at 1000 (SPEC.md 5)
    assert got[3][2] == [schema.FAULT_LINK_LOST, 300, 250]


def test_board_ms_counts_from_the_firmware_s_start_whatever_the_clock_says():
    # a board's ticks start near 0 at power-on, the unix port's at the host's uptime: board_ms
    # counts from the firmware's first poll on both, so a host sees a restart in it; it
    # wraps as ticks do
    for start in (0, 963_980, (1 << 30) - 100):
        board, link, host, pwms = setup(start)
        board.telemetry((start + 250) & ((1 << 30) - 1))
        ((name, _, vals),) = host.read(link)
        assert name == "telemetry" and vals[0] == 250, (start, vals[0])


def test_maintenance_stops_acks_then_reboots():
    rebooted = []
    board, link, host, pwms = setup()
    board.reboot = lambda: rebooted.append(1)
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0)) + host.frame(0x08, 2)
    board.poll(1000)
    assert [g[0] for g in host.read(link)] == ["ack", "ack"] and not board.running()
    board.poll(1050)
    assert rebooted == []  # the ack goes out first
    board.poll(1100)
    assert rebooted == [1]


def test_a_failing_task_is_reported_restarted_and_the_motors_stopped():
    import asyncio

    from tasks import run

    board, link, host, pwms = setup()

    class BrokenImu(FakeImu):
        def __init__(self):
            super().__init__()
            self.reads = 0

        def read(self):
            self.reads += 1
            raise ValueError("garbled sample")

    board.imu = BrokenImu()
    board.telemetry_hz = 0
    link.inbox += host.frame(0x01, 1, (FULL, 0, 0, 0))

    async def main():
        task = asyncio.create_task(run(board, imu_rate_hz=100, max_failures=1000))
        for _ in range(30):
            link.inbox += host.frame(0x03, 2, (0,))  # keep the link alive: only the IMU fails
            await asyncio.sleep_ms(20)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass

    asyncio.run(main())
    got = host.read(link)
    faults = [g for g in got if g[0] == "fault"]
    logs = [g for g in got if g[0] == "log"]
    assert faults and faults[0][2][0] == schema.FAULT_TASK and faults[0][2][2] == 1  # the imu
    assert logs and not board.running()
    assert board.imu.reads >= 2  # restarted


def test_a_fault_while_no_host_talks_waits_for_the_next_session():
    # an IMU lost while no host is connected (USB or radio: nobody may be listening) used to
    # be told to nobody; the next host's session now gets it after its ack (SPEC.md 4)
    board, link, host, pwms = setup()
    board.now_ms = 5000
    board.imu_failed(OSError(19))
    host.read(link)
    link.inbox += host.frame(0x04, 1)
    board.poll(5010)
    got = host.read(link)
    assert [g[0] for g in got[:3]] == ["info", "identity", "ack"], got
    assert [g[2][0] for g in got[3:] if g[0] == "fault"] == [schema.FAULT_IMU], got
    # while a host talks, its faults reach it, and no session owes them again
    link.inbox += host.frame(0x03, 2, (0,))
    board.poll(5020)
    host.read(link)
    board.now_ms = 5030
    board.imu_failed(OSError(19))
    assert [g[2][0] for g in host.read(link) if g[0] == "fault"] == [schema.FAULT_IMU]
    link.inbox += host.frame(0x04, 3)
    board.poll(5040)
    assert [g for g in host.read(link) if g[0] == "fault"] == []
