# Runs under MicroPython: the firmware's costs with the IMU and odometry on.
#   MICROPYPATH=.frozen:firmware/strut:protocol micropython -X heapsize=96k \
#       benchmarks/mp_firmware_bench.py
# Prints: heap after boot, the cost of one IMU step (MPU-6050 read + odometry) and of one
# telemetry frame, the bytes each allocates, and the link loop's period with everything running.
import gc
import time

gc.collect()
heap_before = gc.mem_alloc()

import asyncio  # noqa: E402
from array import array  # noqa: E402

from app import Board  # noqa: E402
from links import Link  # noqa: E402
from motors import DRV8833, Motors  # noqa: E402
from mpu6050 import MPU6050  # noqa: E402
from odometry import Odometry  # noqa: E402


class Pwm:
    def __init__(self):
        self.d = 0

    def freq(self, f=None):
        pass

    def duty_u16(self, d=None):
        if d is not None:
            self.d = d


class Bus:
    # an MPU-6050 register file with a vibrating sample in it
    def __init__(self):
        self.regs = bytearray(128)
        self.regs[0x75] = 0x68
        for k, v in enumerate((812, -1310, 17920, -3920, 420, -260, 9170)):
            self.regs[0x3B + 2 * k] = (v & 0xFFFF) >> 8
            self.regs[0x3C + 2 * k] = v & 0xFF

    def readfrom_mem_into(self, addr, reg, buf):
        r = self.regs
        for i in range(len(buf)):
            buf[i] = r[reg + i]

    def writeto_mem(self, addr, reg, buf):
        pass


class NullLink(Link):
    def readinto(self, buf):
        return None

    def write(self, buf, n):
        pass


motors = Motors([DRV8833(Pwm(), Pwm()) for _ in range(3)])
board = Board(NullLink(), motors, MPU6050(Bus()), Odometry(), lambda: 3.9, telemetry_hz=50)
gc.collect()
print("heap used after boot (modules + board): %d bytes of %d" % (
    gc.mem_alloc() - heap_before, gc.mem_alloc() + gc.mem_free()))


def per_call(fn, n):
    for k in range(50):
        fn(k)
    gc.collect()
    a0 = gc.mem_alloc()
    t0 = time.ticks_us()
    for k in range(n):
        fn(k)
    t1 = time.ticks_us()
    return time.ticks_diff(t1, t0) / n, (gc.mem_alloc() - a0) / n


us, b = per_call(lambda k: board.imu_step(5000), 5000)
print("IMU step (MPU-6050 read + odometry): %.1f us, %.1f bytes allocated" % (us, b))
us, b = per_call(lambda k: board.odometry.update(812, -1310, 17920, 420, -260, 9170, 5000), 5000)
print("  of which the odometry update: %.1f us, %.1f bytes" % (us, b))
us, b = per_call(board.telemetry, 5000)
print("telemetry build + encode: %.1f us/frame, %.1f bytes allocated" % (us, b))
us, b = per_call(board.poll, 5000)
print("link poll (nothing received): %.1f us, %.1f bytes allocated" % (us, b))

hist = array("H", bytes(2 * 400))  # loop periods in 50-us bins, up to 20 ms
count = [0]


async def link_task(until):
    last = time.ticks_us()
    while time.ticks_diff(until, time.ticks_ms()) > 0:
        board.poll(time.ticks_ms())
        await asyncio.sleep_ms(2)
        now = time.ticks_us()
        hist[min(time.ticks_diff(now, last) // 50, 399)] += 1
        count[0] += 1
        last = now


async def imu_task(until):
    last = time.ticks_us()
    while time.ticks_diff(until, time.ticks_ms()) > 0:
        await asyncio.sleep_ms(5)
        now = time.ticks_us()
        board.imu_step(time.ticks_diff(now, last))
        last = now


async def telemetry_task(until):
    while time.ticks_diff(until, time.ticks_ms()) > 0:
        board.telemetry(time.ticks_ms())
        await asyncio.sleep_ms(20)


async def main():
    until = time.ticks_add(time.ticks_ms(), 2000)
    await asyncio.gather(link_task(until), imu_task(until), telemetry_task(until))


gc.collect()
asyncio.run(main())
n = count[0]


def quantile(q):
    seen = 0
    for b in range(400):
        seen += hist[b]
        if seen >= q * n:
            return (b + 1) * 50
    return 20000


top = max(b for b in range(400) if hist[b])
print("link loop (2 ms sleep; IMU at 200 Hz and telemetry at 50 Hz beside it): %d rounds, "
      "period median <= %d us, p99 <= %d, max <= %d" % (n, quantile(0.5), quantile(0.99),
                                                         (top + 1) * 50))
