"""A longer differential fuzz of the host and firmware decoders.

    python tools/fuzz_codecs.py [--cases 20000] [--seed 0]

Well-formed frames of every message are mutated (bit flips, inserted, deleted and injected bytes)
and fed to both decoders; every message and counter must agree, nothing may raise, and the
MicroPython process must survive. Prints the number of cases, bytes and frames decoded.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tensegrity.link.codec import StreamDecoder, encode_raw  # noqa: E402
from tensegrity_protocol import schema  # noqa: E402

from tests.protocol.conftest import MicroPythonCodec  # noqa: E402
from tests.protocol.test_fuzz import fuzz_case  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    mp = MicroPythonCodec()
    host = StreamDecoder()
    n_bytes = n_msgs = 0
    t0 = time.monotonic()
    for case in range(args.cases):
        entry = rng.choice(schema.MESSAGES)
        raw = {f[0]: rng.randint(f[3], f[4]) for f in entry[3]}
        if entry[4] is not None:
            alphabet = "ab c" if entry[4][2] == "ascii" else "ab é"
            raw[entry[4][0]] = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 12)))
        stream = encode_raw(entry[1], rng.randrange(256), raw)
        stream = fuzz_case(rng, stream)
        h = [
            {"name": m.name, "seq": m.seq, "flags": m.flags, "raw": m.raw_dict()}
            for m in host.feed(stream)
        ]
        got = mp.feed(stream)
        if got["msgs"] != h or got["counters"] != host.counters:
            print(
                f"disagreement at case {case}: {stream.hex()}\nhost {h} {host.counters}\n"
                f"firmware {got}",
                file=sys.stderr,
            )
            return 1
        n_bytes += len(stream)
        n_msgs += len(h)
    mp.close()
    print(
        f"{args.cases} cases, {n_bytes} bytes, {n_msgs} messages decoded, both decoders agree; "
        f"counters {host.counters}; {time.monotonic() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
