# Under MicroPython (the unix port): what a signed command costs the board (SPEC.md 7).
#   MICROPYPATH=.frozen:firmware/strut:protocol micropython benchmarks/mp_signing_bench.py HEX...
# argv: the hex of an unsigned and a signed set_speeds frame (made by signing_cost.py), the key.
# Prints JSON: microseconds per frame decoded, per tag checked, bytes allocated per check.
import gc
import json
import sys
from time import ticks_diff, ticks_us

import codec
from auth import Auth

unsigned = bytes.fromhex(sys.argv[1])
signed = bytes.fromhex(sys.argv[2])
key = bytes.fromhex(sys.argv[3])
N = 2000
auth = Auth(key, "/tmp/mp_signing_bench.ctr")
seen = []


def on_message(c):
    seen.append(c.sig_off)


cd = codec.Codec(on_message)


def time_feed(frame):
    gc.collect()
    t = ticks_us()
    for _ in range(N):
        cd.feed(frame)
    return ticks_diff(ticks_us(), t) / N


plain_us = time_feed(unsigned)
signed_us = time_feed(signed)
cd.feed(signed)
# the tag check alone (the counter compare is a few integer operations after it)
gc.collect()
a0 = gc.mem_alloc()
t = ticks_us()
for _ in range(N):
    auth.forget_links()  # each time as the first command of its link: checked in full
    auth.floor = 0
    auth.reserved = (1 << 48) - 1  # no flash write inside the timing (a host counter is ~2^47)
    r = auth.check(cd.pkt, cd.sig_off)
check_us = ticks_diff(ticks_us(), t) / N
alloc = (gc.mem_alloc() - a0) / N
print(json.dumps({"decode_unsigned_us": plain_us, "decode_signed_us": signed_us,
                  "check_us": check_us, "bytes_per_check": alloc, "verdict": r}))
