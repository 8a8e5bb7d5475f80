"""The smallest MicroPython heap in which the firmware boots and streams, from source and .mpy,
on the tests' 64-bit unix port and on a 32-bit (x86) build of MicroPython's unix port.

    python benchmarks/firmware_heap.py [--source MICROPYTHON_SOURCE]

The real main.py on the strict virtual board (tensegrity.vboard), with its IMU, odometry,
50-Hz telemetry and signed commands (a key in tensegrity.key), run with `micropython -X
heapsize=N`: a heap passes when a host gets the board's info and 20 telemetry frames and has
10 signed heartbeats acked, with no MemoryError on the console. Bisected in 1-KB steps.

A 64-bit port's objects are larger than a board's; the 32-bit build's are a board's size. It
is built from a MicroPython source tree (--source; gcc-multilib's `gcc -m32` as the
cross-compiler, as MicroPython's ports/unix/README.md describes for x86) into build/mp-x86/.
What the unix port keeps on the heap and a board keeps in flash is measured apart and taken
off: the virtual hardware's Python modules (machine, network: C modules in a board's ROM) and
the start-up script that runs boot.py and main.py. On an ESP32-WROOM with MicroPython about
110 KB of heap is free at the REPL; the target is a peak under 64 KB as .mpy.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tensegrity.flash import board_config, compile_mpy, firmware_files  # noqa: E402
from tensegrity.link.session import LinkError  # noqa: E402
from tensegrity.robots.strut import StrutRobot  # noqa: E402
from tensegrity.vboard import VirtualBoard  # noqa: E402
from tensegrity.vboard.files import micropython_command  # noqa: E402

KEY = bytes(range(32))


def build_x86(source: Path) -> str:
    """MicroPython's unix port for x86 (32-bit), built once into build/mp-x86/."""
    out = ROOT / "build" / "mp-x86"
    exe = out / "micropython"
    if exe.exists():
        return str(exe)
    if not Path("/usr/lib/gcc/x86_64-linux-gnu").exists() or not shutil.which("gcc"):
        raise SystemExit("a 32-bit build needs gcc and gcc-multilib (apt-get install gcc-multilib)")
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "micropython"
        shutil.copytree(source, tree, symlinks=True, ignore=shutil.ignore_patterns(".git"))
        tools = Path(tmp) / "bin"
        tools.mkdir()
        for name, real in (("gcc", "gcc -m32"), ("g++", "g++ -m32")):
            w = tools / f"i686-linux-gnu-{name}"
            w.write_text(f'#!/bin/sh\nexec {real} "$@"\n')
            w.chmod(0o755)
        for name in ("ar", "size", "strip", "objcopy", "nm", "ld", "as"):
            (tools / f"i686-linux-gnu-{name}").symlink_to(shutil.which(name))
        manifest = Path(tmp) / "manifest.py"  # asyncio only: a board freezes it too
        manifest.write_text('include("$(MPY_DIR)/extmod/asyncio")\n')
        lib = tree / "lib" / "micropython-lib"
        lib.mkdir(parents=True, exist_ok=True)
        (lib / "README.md").touch()  # nothing is taken from it (the manifest above)
        env = {**os.environ, "PATH": f"{tools}:{os.environ['PATH']}"}
        cmd = [
            "make",
            "-C",
            str(tree / "ports" / "unix"),
            "-j2",
            "VARIANT=standard",
            "CROSS_COMPILE=i686-linux-gnu-",
            "MICROPY_PY_FFI=0",
            "MICROPY_PY_BTREE=0",
            "MICROPY_PY_SSL=0",
            "MICROPY_SSL_AXTLS=0",
            "MICROPY_SSL_MBEDTLS=0",
            f"FROZEN_MANIFEST={manifest}",
        ]
        for step in (["make", "-C", str(tree / "mpy-cross"), "-j2"], cmd):
            p = subprocess.run(step, env=env, capture_output=True, text=True)
            if p.returncode:
                raise SystemExit(
                    f"building MicroPython failed:\n{p.stdout[-1500:]}{p.stderr[-1500:]}"
                )
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(tree / "ports" / "unix" / "build-standard" / "micropython", exe)
    return str(exe)


def install(root: Path, mpy: str | None, firmware: bool = True, signed: bool = True) -> None:
    """The firmware on a board filesystem; mpy: precompiled for that mpy-cross architecture."""
    (root / "strut").mkdir(parents=True)
    if firmware:
        files = firmware_files()
        if mpy:
            files = compile_mpy(files, "unix", root.parent / "mpy", march=mpy)
        for local, remote in files:
            shutil.copy(local, root / remote)
        if signed:
            (root / "tensegrity.key").write_bytes(KEY)
    else:  # nothing but a report of the heap the unix port's stand-ins take
        (root / "main.py").write_text("import gc\ngc.collect()\nprint('HEAP', gc.mem_alloc())\n")
    cfg = board_config("virtual", None)
    (root / "strut" / "config.json").write_text(json.dumps(cfg))


def streams(exe: str, heap_kb: int, mpy: str | None, signed: bool) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "board"
        (Path(tmp) / "mpy").mkdir()
        install(root, mpy, signed=signed)
        board = VirtualBoard(root, heap=f"{heap_kb}k", interpreter=exe).start()
        try:
            # a small heap collects more often and boots slower: wait for the answer or the
            # MemoryError, not for a deadline a slow boot would miss
            deadline = time.monotonic() + 20
            robot = None
            while robot is None and time.monotonic() < deadline:
                if b"MemoryError" in board.console or b">>>" in board.console:
                    return False
                try:
                    robot = StrutRobot(board.device, key=KEY if signed else None)
                except LinkError:
                    time.sleep(0.5)
            if robot is None:
                return False
            try:
                while robot.message_counts["telemetry"] < 20 and time.monotonic() < deadline:
                    robot.hold(0.1)
                for k in range(10):
                    robot.command("heartbeat", host_ms=k)  # raises unless acked
                ok = robot.message_counts["telemetry"] >= 20
            except Exception:  # noqa: BLE001 - a board that ran out of memory answers nothing
                ok = False
            finally:
                robot.port.close()
            return ok and b"MemoryError" not in board.console
        finally:
            board.close()


def baseline(exe: str) -> int:
    """Bytes the unix port holds after its virtual hardware and start-up, with no firmware:
    in a board's ROM."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "board"
        install(root, None, firmware=False)
        board = VirtualBoard(root, heap="256k", interpreter=exe).start()
        try:
            deadline = time.monotonic() + 10
            while b"HEAP" not in board.console and time.monotonic() < deadline:
                time.sleep(0.05)
            m = re.search(rb"HEAP (\d+)", bytes(board.console))
            if m is None:
                raise SystemExit(f"no heap report: {bytes(board.console)[-300:]!r}")
            return int(m.group(1))
        finally:
            board.close()


def smallest(exe: str, mpy: str | None, signed: bool, lo: int = 16, hi: int = 200) -> int:
    if not streams(exe, hi, mpy, signed):
        raise SystemExit(f"the firmware does not stream even in {hi} KB")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if streams(exe, mid, mpy, signed):
            hi = mid
        else:
            lo = mid
    return hi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", type=Path, help="a MicroPython source tree, for the 32-bit build")
    ap.add_argument("--unsigned", action="store_true", help="no key: unsigned commands (1.0)")
    args = ap.parse_args()
    ports = [("unix port, x64 (the tests')", micropython_command(), "x64")]
    if args.source is not None:
        ports.append(("unix port, x86 (32-bit)", build_x86(args.source), "x86"))
    what = "unsigned" if args.unsigned else "signed"
    print(f"smallest heap in which the firmware boots, streams and takes {what} commands, IMU on")
    for name, exe, march in ports:
        version = subprocess.run(
            [exe, "-c", "import sys;print(sys.implementation.version)"],
            capture_output=True,
            text=True,
        ).stdout.strip()
        base = baseline(exe)
        print(f"{name}, MicroPython {version}: the stand-ins for ROM take {base / 1024:.1f} KB")
        for mpy in (None, march):
            kb = smallest(exe, mpy, not args.unsigned)
            print(
                f"  {'precompiled .mpy' if mpy else 'from source':17s} {kb} KB of heap; "
                f"{kb - base / 1024:.1f} KB without the stand-ins",
                flush=True,
            )


if __name__ == "__main__":
    main()
