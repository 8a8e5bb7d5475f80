# Under MicroPython: the IMU step, the odometry, the link poll and telemetry allocate nothing.
import gc

from board_helpers import setup
from links import Link


def test_imu_odometry_and_telemetry_allocate_nothing():
    from fakes import FakeI2C
    from mpu6050 import MPU6050
    from odometry import Odometry

    board, link, host, pwms = setup()
    bus = FakeI2C()
    regs = {0x75: 0x68}
    for k, v in enumerate((300, -200, 16000, 0, 40, -25, 9000)):
        regs[0x3B + 2 * k] = (v & 0xFFFF) >> 8
        regs[0x3C + 2 * k] = v & 0xFF
    bus.device(0x68, regs)
    board.imu = MPU6050(bus)
    board.odometry = Odometry()

    class Null(Link):
        def readinto(self, buf):
            return None

        def write(self, buf, n):
            pass

    board.link = Null()
    for k in range(50):
        board.imu_step(5000)
        board.telemetry(1000 + k)
    gc.collect()
    a = gc.mem_alloc()
    for k in range(300):
        board.imu_step(4900 + k % 200)
        board.poll(2000 + k)
        if k % 4 == 0:
            board.telemetry(2000 + k)
    assert gc.mem_alloc() - a == 0, gc.mem_alloc() - a


def test_tcp_link_polls_allocate_nothing():
    from links import TcpLink

    link = TcpLink(0, "127.0.0.1")  # port 0: any free one; nobody connects
    buf = bytearray(64)
    for _ in range(10):
        link.opened()
        link.readinto(buf)
    gc.collect()
    a = gc.mem_alloc()
    for _ in range(500):
        link.opened()
        link.readinto(buf)
    assert gc.mem_alloc() - a == 0, gc.mem_alloc() - a
    link.server.close()


def test_clamped_encoding_allocates_nothing():
    from array import array

    from codec import Codec

    c = Codec()
    vals = array("i", [40000] * 24)
    for _ in range(5):
        c.encode(0x82, 1, vals, None, True)
    gc.collect()
    a = gc.mem_alloc()
    for k in range(300):
        vals[4] = 40000 + k
        c.encode(0x82, k & 0xFF, vals, None, True)
    assert gc.mem_alloc() - a == 0, gc.mem_alloc() - a


class Replay(Link):
    """A link that hands out prepared bytes and drops what the board sends: no allocation."""

    def __init__(self, data):
        self.data = data
        self.at = 0

    def readinto(self, buf):
        n = min(len(buf), len(self.data) - self.at)
        if n <= 0:
            return None
        for i in range(n):
            buf[i] = self.data[self.at + i]
        self.at += n
        return n

    def write(self, buf, n):
        pass



def test_signed_commands_allocate_nothing():
    # SPEC.md 7 on a board with a key: checking and acting on signed heartbeats and set_speeds,
    # and refusing wrongly signed ones, allocate nothing (hashlib made ~500 B per command)
    from auth import RESERVE, Auth
    from motors import DRV8833, FULL, Motors

    class NullPWM:  # the fakes' PWM records every duty (a list that grows): not here
        def freq(self, f=None):
            return 20000

        def duty_u16(self, d=None):
            return 0

    key = bytes(range(32))
    board, link, host, pwms = setup()
    board.motors = Motors([DRV8833(NullPWM(), NullPWM()) for _ in range(3)], kick_ms=0)
    board.auth = Auth(key, "/tmp/fw_test_alloc_%d.ctr" % __import__("time").ticks_us())
    # the floor's rare writes to flash allocate (a file, its text): here one, before the count,
    # as for a board that has run a while (its reservation grown to RESERVE)
    board.auth.step = RESERVE
    gc.collect()
    frames = bytearray(48 * 40)  # room for them all: no growth, no fragments
    n = 0
    for k in range(1, 49):
        if k % 3 == 0:
            f = host.frame(0x01, k & 0xFF, (FULL // 2, -FULL // 3, 1000, 0), key=key)
        elif k % 7 == 0:
            f = host.frame(0x03, k & 0xFF, (k,), key=bytes(32))  # the wrong key
        else:
            f = host.frame(0x03, k & 0xFF, (k,), key=key)
        frames[n : n + len(f)] = f
        n += len(f)
    frames = memoryview(frames)[:n]
    board.link = Replay(frames)
    for t in range(6):  # the first commands: the floor's write to flash, the link's slot
        board.poll(1000 + t)
    gc.collect()
    a = gc.mem_alloc()
    t = 1006
    while board.link.at < len(frames):
        board.poll(t)
        t += 1
    assert board.running() and board.auth.refused == 4
    assert gc.mem_alloc() - a == 0, gc.mem_alloc() - a
