"""The conformance kit's mutation score: `tensegrity protocol check` (the library behind it, at
its default settings) against each mutant firmware of benchmarks/protocol_mutants.py on the
strict virtual board, and against the unmodified firmware on every kind of board the mutants
use. A mutant is killed when any rule fails; the unmodified firmware must pass every rule.

    python benchmarks/protocol_mutation.py [--workers 2] [--examples 25] [--only TEXT]
                                           [--seed N] [--all-rules] [--clean-runs N]

Prints one line per board (killed or survived, by which rule, in how many seconds), the
mutation score, the slowest board, and what the kit cannot observe. Exit status 1 if a mutant
survived, the unmodified firmware failed, or a board took 60 s or more.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from protocol_mutants import MUTANTS, UNOBSERVABLE, Mutant  # noqa: E402

BOARD_ID = (42).to_bytes(8, "little")
LIMIT_S = 60.0


def _root(tmp: Path, mode: str, mutant: Mutant | None, key: bytes | None) -> tuple[Path, int]:
    from tensegrity.flash import board_config
    from tensegrity.vboard import install_firmware

    root = tmp / "board"
    install_firmware(root)
    cfg = board_config("virtual", None)
    cfg["name"] = "virtual"
    port = 0
    if mode.startswith("tcp"):
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        cfg.update(link="tcp", tcp_port=port, tcp_host="127.0.0.1", wifi_ssid="lab")
    (root / "strut" / "config.json").write_text(json.dumps(cfg))
    if key is not None:
        (root / "tensegrity.key").write_bytes(key)
    if mutant is not None:
        path = root / "strut" / mutant.file
        text = path.read_text()
        if text.count(mutant.old) != 1:
            raise SystemExit(
                f"mutant {mutant.name!r}: its text is in {mutant.file} "
                f"{text.count(mutant.old)} times, not once: the firmware changed, edit the mutant"
            )
        path.write_text(text.replace(mutant.old, mutant.new))
    return root, port


def applies(mutant: Mutant) -> bool:
    """Whether the mutant's text is in the firmware exactly once (else it mutates nothing)."""
    path = Path(__file__).resolve().parent.parent / "firmware" / "strut" / mutant.file
    return path.read_text().count(mutant.old) == 1


def run_board(mutant: Mutant | None, mode: str, examples: int, seed, all_rules: bool, only=None):
    """(failed rules, seconds, console tail) of the kit against one board (`only`: a rule
    filter, as conformance.check takes)."""
    from tensegrity.link import keys
    from tensegrity.link.conformance import check
    from tensegrity.vboard import VirtualBoard

    key = keys.new_key() if mode in ("key", "tcp") else None
    with tempfile.TemporaryDirectory() as tmp:
        root, port = _root(Path(tmp), mode, mutant, key)
        vb = VirtualBoard(root, uid=BOARD_ID)
        vb.start()
        try:
            if port:
                _wait_tcp(port)
            url = f"socket://127.0.0.1:{port}" if port else vb.device

            # the USB board without a key is reset as mpremote reset does; the others are
            # power-cycled: the kit knows which, and checks what each session is told
            kind = "reset" if mode == "plain" else "power"

            def reboot() -> None:
                n = len(vb.resets)
                if kind == "reset":
                    vb.machine_reset()
                else:
                    vb.power_cycle()
                end = time.monotonic() + 10
                while len(vb.resets) == n and time.monotonic() < end:
                    time.sleep(0.01)

            t = time.monotonic()
            failed = []
            rules = check(url, key, examples, reboot=reboot, seed=seed, only=only, reboot_kind=kind)
            for r in rules:
                if not r.passed:
                    failed.append((r.rule.split(":")[0], r.detail.splitlines()[0][:100]))
                    if mutant is not None and not all_rules:
                        break  # killed
            return failed, time.monotonic() - t, bytes(vb.console[-300:])
        finally:
            vb.close()


def _wait_tcp(port: int) -> None:
    import socket

    end = time.monotonic() + 15
    while time.monotonic() < end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError("the virtual board did not listen")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--examples", type=int, default=25, help="the kit's default: 25")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--only", default=None, help="mutants whose name contains this text")
    ap.add_argument("--all-rules", action="store_true", help="every rule, not the first FAIL")
    ap.add_argument(
        "--clean-runs",
        type=int,
        default=1,
        help="runs of the unmodified firmware on each kind of board (each must pass every rule)",
    )
    args = ap.parse_args()
    mutants = [m for m in MUTANTS if args.only is None or args.only in m.name]
    stale = [m.name for m in mutants if not applies(m)]
    if stale:
        raise SystemExit("the firmware changed under these mutants, edit them: " + "; ".join(stale))
    modes = ("plain", "key", "tcp", "tcp-plain")
    jobs: list[tuple[Mutant | None, str]] = [
        (None, mode) for _ in range(args.clean_runs) for mode in modes
    ]
    jobs += [(m, mode) for m in mutants for mode in m.modes]
    t0 = time.monotonic()
    with ThreadPoolExecutor(args.workers) as pool:
        futures = [
            pool.submit(run_board, m, mode, args.examples, args.seed, args.all_rules)
            for m, mode in jobs
        ]
        results = []
        for (m, mode), f in zip(jobs, futures, strict=True):
            failed, seconds, console = f.result()
            results.append((m, mode, failed, seconds))
            name = "unmodified firmware" if m is None else m.name
            if m is None:
                verdict = "PASS" if not failed else "FAIL " + "; ".join(r for r, _ in failed)
            else:
                verdict = f"killed by {failed[0][0]}" if failed else f"SURVIVED (aimed at {m.rule})"
                if failed and failed[0][0] != m.rule:
                    verdict += f" (aimed at {m.rule})"
            print(f"{seconds:5.1f} s  {mode:5s}  {name:52s} {verdict}", flush=True)
            if m is None and failed:
                for rule_name, detail in failed:
                    print(f"          {rule_name}: {detail}")
    wall = time.monotonic() - t0
    boards = [r for r in results if r[0] is not None]
    killed = {m.name for m, _, failed, _ in boards if failed}
    survivors = [m.name for m in mutants if m.name not in killed]
    clean = all(not failed for m, _, failed, _ in results if m is None)
    slowest = max(results, key=lambda r: r[3])
    print()
    print(
        f"mutation score: {len(killed)} of {len(mutants)} mutants killed "
        f"({100 * len(killed) / max(len(mutants), 1):.0f}%) at --examples {args.examples}"
        + ("" if args.seed is None else f", seed {args.seed}")
    )
    runs = "" if args.clean_runs == 1 else f", {args.clean_runs} runs each"
    clean_n = sum(1 for m, _, failed, _ in results if m is None and not failed)
    print(
        f"unmodified firmware: {'passes every rule' if clean else 'FAILS'} "
        f"({', '.join(modes)}{runs}: {clean_n} of {args.clean_runs * len(modes)} passed)"
    )
    print(
        f"slowest board: {slowest[3]:.1f} s ({slowest[1]}, "
        f"{'unmodified' if slowest[0] is None else slowest[0].name}); "
        f"{len(results)} boards in {wall:.0f} s on {args.workers} workers"
    )
    if survivors:
        print("survived: " + "; ".join(survivors))
    print("not observable through the protocol (no mutant scored):")
    for what, why in UNOBSERVABLE:
        print(f"  {what}: {why}")
    ok = not survivors and clean and slowest[3] < LIMIT_S
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
