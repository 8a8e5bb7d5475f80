# Runs under MicroPython: encode + decode cost of a telemetry frame, and heap allocated per frame.
#   MICROPYPATH=firmware/strut:protocol micropython benchmarks/mp_codec_bench.py
import gc
import time
from array import array

import codec

N = 20000
c = codec.Codec()
vals = array(
    "i",
    [123456, 1000, -2, 980, 1, 2, 3, 100, -200, 31416, 5, -6, 127, -127, 0, 200, 3, 1] + [0] * 6,
)
for k in range(200):  # warm up
    n = c.encode(0x82, k, vals)
    c.feed(c.tx, n)
gc.collect()
a0 = gc.mem_alloc()
t0 = time.ticks_us()
for k in range(N):
    vals[0] = k
    n = c.encode(0x82, k, vals)
    c.feed(c.tx, n)
t1 = time.ticks_us()
a1 = gc.mem_alloc()
t2 = time.ticks_us()
for k in range(N):
    n = c.encode(0x82, k, vals)
t3 = time.ticks_us()
print("frames", N, "decoded", c.counters[0] - 200)
print("encode+decode us/frame", time.ticks_diff(t1, t0) / N)
print("encode alone us/frame", time.ticks_diff(t3, t2) / N)
print("bytes allocated per frame", (a1 - a0) / N)
print("frame bytes", n)
