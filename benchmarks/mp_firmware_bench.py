# Runs under MicroPython: the firmware's main-loop period and jitter, telemetry cost, heap use.
#   MICROPYPATH=.frozen:firmware/strut:protocol micropython -X heapsize=96k \
#       benchmarks/mp_firmware_bench.py
import gc
import time

gc.collect()
heap_before = gc.mem_alloc()

import asyncio  # noqa: E402

import virtual_hw as hw  # noqa: E402
from app import Board  # noqa: E402
from motors import DRV8833, Motors  # noqa: E402


class NullLink:
    def readinto(self, buf):
        return None

    def write(self, buf, n):
        pass


motors = Motors([DRV8833(hw.PWM(), hw.PWM()) for _ in range(3)])
board = Board(NullLink(), motors, telemetry_hz=200)
gc.collect()
print("heap used after boot (modules + board): %d bytes of %d" % (
    gc.mem_alloc() - heap_before, gc.mem_alloc() + gc.mem_free()))

N = 5000
for k in range(100):
    board.telemetry(k)
t0 = time.ticks_us()
for k in range(N):
    board.telemetry(k)
t1 = time.ticks_us()
print("telemetry build+encode: %.2f us/frame" % (time.ticks_diff(t1, t0) / N))

periods = []


async def link_task(until):
    last = time.ticks_us()
    while time.ticks_diff(until, time.ticks_ms()) > 0:
        board.poll(time.ticks_ms())
        await asyncio.sleep_ms(2)
        now = time.ticks_us()
        periods.append(time.ticks_diff(now, last))
        last = now


async def telemetry_task(until):
    while time.ticks_diff(until, time.ticks_ms()) > 0:
        board.telemetry(time.ticks_ms())
        await asyncio.sleep_ms(5)


async def main():
    until = time.ticks_add(time.ticks_ms(), 2000)
    await asyncio.gather(link_task(until), telemetry_task(until))


gc.collect()
a0 = gc.mem_alloc()
asyncio.run(main())
periods.sort()
n = len(periods)
print("link loop (2 ms sleep, telemetry at 200 Hz beside it): %d rounds, period mean %.0f us, "
      "median %d, p99 %d, max %d" % (n, sum(periods) / n, periods[n // 2], periods[n * 99 // 100],
                                     periods[-1]))
print("heap allocated over the 2-s run: %d bytes (asyncio's own and the period list)"
      % (gc.mem_alloc() - a0))
