"""`tensegrity protocol check` against the real firmware (on the strict virtual board), signed
and not, and against a lax board it must fail."""

import binascii
import contextlib
import os
import pty
import struct
import subprocess
import sys
import threading
import tty

from cobs import cobs
from tensegrity.link import keys

from tests.firmware.virtual import virtual_board

BOARD_ID = 42  # virtual_board's unique id, little-endian


def check(port, *args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "tensegrity", "protocol", "check", "--port", port, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_the_firmware_passes_every_rule(tmp_path):
    from tensegrity.link.conformance import RULES

    with virtual_board(tmp_path, tcp=False) as board:
        p = check(board.device, "--examples", "15")
    assert p.returncode == 0, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    not_run = [r for r in RULES if "key" in r.needs or "reboot" in r.needs or "tcp" in r.needs]
    assert sum(line.startswith("PASS") for line in lines) == len(RULES) - len(not_run), p.stdout
    assert not any(line.startswith("FAIL") for line in lines), p.stdout
    assert "NOT RUN  signing.tags" in p.stdout and "NOT RUN  reboot.first_seq" in p.stdout
    assert "needs a way to reboot the board (--reboot COMMAND)" in p.stdout
    assert lines[-1] == f"all rules run passed, {len(not_run)} not run; motors stopped"


def test_the_signed_firmware_passes_the_signing_rule_with_its_key_found_by_id(tmp_path):
    root = tmp_path / "board"  # where virtual_board puts the board's filesystem
    key = keys.new_key()
    keys.write_key(keys.key_path(BOARD_ID), key)
    root.mkdir()
    (root / "tensegrity.key").write_bytes(key)
    with virtual_board(tmp_path, tcp=False) as board:
        p = check(board.device, "--examples", "15")
        assert p.returncode == 0, p.stdout + p.stderr
        for name in ("signing.unsigned", "signing.tags", "signing.counters", "signing.links"):
            assert f"PASS  {name}" in p.stdout, p.stdout
        wrong = tmp_path / "wrong.key"
        keys.write_key(wrong, bytes(32))
        p = check(board.device, "--key", str(wrong), "--examples", "5")
    assert p.returncode == 1
    assert p.stdout.startswith("FAIL  session.open") and "the key is not the board's" in p.stdout


class LaxBoard:
    """A board that acks every frame with a good CRC: no version, flags, length or range
    checks, no seq rules, no safety. What the checker exists to catch."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        self.seq = 0
        self.running = True
        threading.Thread(target=self._serve, daemon=True).start()

    def _send(self, msg_id: int, payload: bytes) -> None:
        packet = struct.pack("<BBBBB", 1, 0, self.seq, msg_id, len(payload)) + payload
        packet += struct.pack("<I", binascii.crc32(packet))
        self.seq = (self.seq + 1) & 0xFF
        os.write(self.master, cobs.encode(packet) + b"\x00")

    def _serve(self) -> None:
        buf = b""
        while self.running:
            try:
                buf += os.read(self.master, 4096)
            except OSError:
                return
            *frames, buf = buf.split(b"\x00")
            for f in frames:
                try:
                    p = cobs.decode(f)
                except cobs.DecodeError:
                    continue
                if len(p) < 9 or binascii.crc32(p[:-4]) != struct.unpack("<I", p[-4:])[0]:
                    continue
                if p[3] == 0x04:
                    self._send(0x83, struct.pack("<BBBBBQ", 1, 0, 1, 0, 3, BOARD_ID) + b"lax")
                self._send(0x80, bytes([p[2], p[3]]))


def test_a_lax_board_fails_with_the_smallest_frame_named():
    board = LaxBoard()
    try:
        p = check(board.device, "--examples", "20")
    finally:
        board.running = False
    assert p.returncode == 1, p.stdout
    out = p.stdout
    assert "PASS  session.open" in out and "FAIL  refusals.version" in out, out
    assert "smallest failing frame:" in out
    # the shrunk frame: a version-1 header and few bytes, not a random long one
    lines = out.splitlines()
    at = next(i for i, x in enumerate(lines) if x.startswith("FAIL  refusals.random"))
    line = lines[at + 1]
    assert "smallest failing frame" in line, out
    assert len(line.split(":", 1)[1].split()) <= 16, line
    assert "FAIL  link_loss:" in out and "FAIL  seq.window" in out
    assert "rule(s) failed" in out.splitlines()[-1] and out.rstrip().endswith("motors stopped")


@contextlib.contextmanager
def _signed_tcp_board(tmp_path):
    """(url, key file, pid) of the board served by `python -m tensegrity.vboard`, signing, on
    TCP, which SIGHUP reboots (power off and on)."""
    import socket as socketlib

    root = tmp_path / "board"
    key = keys.new_key()
    keyfile = tmp_path / "board.key"
    keys.write_key(keyfile, key)
    with socketlib.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tensegrity.vboard",
            str(root),
            "--listen",
            f"tcp://127.0.0.1:{port}",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        proc.stdout.readline()
        (root / "tensegrity.key").write_bytes(key)
        os.kill(proc.pid, 1)  # SIGHUP: the board starts again, with its key
        _wait_signing(port)
        yield f"socket://127.0.0.1:{port}", keyfile, proc.pid
    finally:
        proc.terminate()
        proc.wait()


def test_the_signed_tcp_firmware_passes_every_rule_rebooted_through_the_command(tmp_path):
    # rebooted by the user's command (its SIGHUP): every rule runs, none is left out
    with _signed_tcp_board(tmp_path) as (url, keyfile, pid):
        p = check(url, "--key", str(keyfile), "--reboot", f"kill -HUP {pid}; sleep 1")
    assert p.returncode == 0, p.stdout + p.stderr
    # every rule but the one for a board without a key
    not_run = [line for line in p.stdout.splitlines() if line.startswith("NOT RUN")]
    assert [line.split()[2] for line in not_run] == ["tcp.new_host:"], p.stdout
    assert "FAIL" not in p.stdout, p.stdout
    for name in (
        "signing.tcp",
        "reboot.floor",
        "reboot.first_seq",
        "reboot.reservation",
        "signing.fault8",
        "tcp.own_decoder",
        "tcp.numbering",
        "tcp.no_holder",
        "tcp.takeover",
    ):
        assert f"PASS  {name}" in p.stdout, p.stdout
    assert p.stdout.splitlines()[-1] == "all rules run passed, 1 not run; motors stopped"


def test_a_reboot_command_that_reboots_nothing_fails_the_rules_that_need_a_reboot(tmp_path):
    # `protocol check --reboot true`: the command's own reboot runner, on the reboot rules
    from tensegrity.cli.protocol import _shell_reboot
    from tensegrity.link import conformance

    with _signed_tcp_board(tmp_path) as (url, keyfile, _):
        results = list(
            conformance.check(
                url,
                keys.read_key(keyfile),
                reboot=_shell_reboot("true"),
                only=lambda r: r.key.startswith("reboot."),
            )
        )
    lines = "\n".join(r.line() for r in results)
    assert [r.rule.split(":")[0] for r in results[1:]] == [
        "reboot.floor",
        "reboot.first_seq",
        "reboot.reservation",
    ]
    assert not any(r.passed for r in results[1:]), lines
    assert lines.count("the board did not reboot: its uptime went on") == 3, lines


def test_an_unexpected_error_fails_its_rule_with_the_frames_and_the_next_rule_runs(tmp_path):
    from tensegrity.link import conformance
    from tensegrity.link.conformance.registry import Rule

    def breaks(board, settings):
        board.heartbeat_after(b"")
        raise KeyError("a parse the rule did not expect")

    rules = [conformance.RULES[0], Rule("broken", "4", "raises", breaks)]
    rules.append(next(r for r in conformance.RULES if r.key == "refusals.version"))
    saved = list(conformance.RULES)
    conformance.RULES[:] = rules
    try:
        with virtual_board(tmp_path, tcp=False) as board:
            results = list(conformance.check(board.device, examples=3))
    finally:
        conformance.RULES[:] = saved
    assert [r.passed for r in results] == [True, False, True]
    broken = results[1]
    assert broken.detail == "unexpected KeyError: 'a parse the rule did not expect'"
    text = broken.line()
    assert "the last frames exchanged:" in text and "got  ack" in text and "sent 02 01" in text


def test_a_board_late_once_is_measured_again_and_one_late_every_time_fails(tmp_path):
    """A timing rule the board misses (Late) runs again, up to LATE_TRIES times: late once
    then on time passes, saying so; late every time fails with every measurement."""
    from tensegrity.link import conformance
    from tensegrity.link.conformance.board import Late
    from tensegrity.link.conformance.registry import Rule

    calls = {"once": 0, "always": 0}

    def late_once(board, settings):
        calls["once"] += 1
        board.heartbeat_after(b"")
        if calls["once"] == 1:
            raise Late("the stop came 262 ms (board_ms) after the motor was seen running")
        return 1

    def late_always(board, settings):
        calls["always"] += 1
        raise Late(f"a frame every {60 + calls['always']} ms (board_ms), not 50")

    saved = list(conformance.RULES)
    conformance.RULES[:] = [
        saved[0],
        Rule("late.once", "4", "late once", late_once),
        Rule("late.always", "4", "late always", late_always),
    ]
    try:
        with virtual_board(tmp_path, tcp=False) as board:
            results = list(conformance.check(board.device, examples=3))
    finally:
        conformance.RULES[:] = saved
    once, always = results[1], results[2]
    assert once.passed and calls["once"] == 2
    assert "late once, then on time when measured again: the stop came 262 ms" in once.line()
    assert not always.passed and calls["always"] == conformance.LATE_TRIES == 3
    assert always.detail == (
        "a frame every 61 ms (board_ms), not 50; again: a frame every 62 ms (board_ms), not 50; "
        "again: a frame every 63 ms (board_ms), not 50"
    )


def test_the_rule_table_in_the_docs_is_the_kits():
    p = subprocess.run(
        [sys.executable, "tools/make_rule_table.py", "--check"], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stdout + p.stderr


def _mutant(name):
    sys.path.insert(0, "benchmarks")
    from protocol_mutants import MUTANTS

    return next(m for m in MUTANTS if m.name == name)


def test_the_kit_fails_a_board_that_never_checks_the_tag_and_one_that_yields_its_tcp_link():
    # two of the mutant firmwares of benchmarks/protocol_mutants.py (the benchmark runs all)
    sys.path.insert(0, "benchmarks")
    from protocol_mutation import run_board

    failed, seconds, _ = run_board(_mutant("the tag never checked"), "key", 25, None, False)
    assert failed and failed[0][0] == "signing.tags", failed
    assert "signed with another key got ack" in failed[0][1]
    failed, seconds, _ = run_board(_mutant("a TCP newcomer takes the link"), "tcp", 25, None, False)
    assert failed and failed[0][0] == "signing.tcp", failed


def test_every_mutant_changes_the_firmware_it_names():
    # a mutant whose text the firmware no longer holds mutates nothing, and would survive
    sys.path.insert(0, "benchmarks")
    from protocol_mutants import MUTANTS
    from protocol_mutation import applies

    assert [m.name for m in MUTANTS if not applies(m)] == []
    assert len({m.name for m in MUTANTS}) == len(MUTANTS)


def test_the_tcp_rules_pass_the_firmware_and_fail_a_shared_decoder_and_an_unheld_link():
    # SPEC.md 4 on TCP (revision 1.4): the unmodified firmware passes the tcp.* rules, with
    # and without a key; a board with one decoder for every connection, and one that lets the
    # next connection hold a link nobody holds, fail the rule aimed at them
    sys.path.insert(0, "benchmarks")
    from protocol_mutation import run_board

    def tcp_rules(r):
        return r.key.startswith("tcp.")

    for mode in ("tcp", "tcp-plain"):
        failed, _, console = run_board(None, mode, 25, None, True, tcp_rules)
        assert failed == [], (mode, failed, console)
    for name, rule_key in (
        ("one decoder for every connection", "tcp.own_decoder"),
        ("the next connection holds a link nobody holds", "tcp.no_holder"),
        ("a newcomer's frames take the holder's numbers", "tcp.numbering"),
    ):
        failed, _, _ = run_board(_mutant(name), "tcp", 25, None, False, tcp_rules)
        assert failed and failed[0][0] == rule_key, (name, failed)


def test_the_restart_a_reboot_is_told_is_checked_for_the_kind_of_reboot():
    # SPEC.md 4: after a reset nobody asked for through the protocol (mpremote reset), the
    # session gets fault 9 with the cause; after a power cycle, nothing
    sys.path.insert(0, "benchmarks")
    from protocol_mutation import run_board

    def first_seq(r):
        return r.key == "reboot.first_seq"

    failed, _, console = run_board(None, "plain", 25, None, True, first_seq)  # reset
    assert failed == [], (failed, console)
    failed, _, _ = run_board(
        _mutant("fault 9 missing after a reset"), "plain", 25, None, False, first_seq
    )
    assert failed and "got no fault 9" in failed[0][1], failed
    failed, _, _ = run_board(_mutant("fault 9 after a power-on"), "key", 25, None, False, first_seq)
    assert failed and "a power-on is no fault" in failed[0][1], failed


def _wait_signing(port: int) -> None:
    """Until the board on the port answers get_info with an identity that says it signs."""
    import socket as socketlib
    import time

    from tensegrity.link.codec import StreamDecoder, encode

    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            with socketlib.create_connection(("127.0.0.1", port), timeout=0.5) as c:
                c.sendall(encode("get_info", 1))
                dec = StreamDecoder()
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    for m in dec.feed(c.recv(4096)):
                        if m.name == "identity" and m.fields()["signing"] == 1:
                            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError("the board did not come back signing")


def test_a_late_answer_to_an_earlier_get_info_does_not_fail_a_correct_board(tmp_path):
    # on a laptop at a load of 8-15 the kit gave up on its first get_info, asked again, and
    # the first one's late ack came before the second's info: "answered ['ack', 'info',
    # 'identity', 'ack'], not info before ack", against a board that did nothing wrong
    from tensegrity.link.conformance import Settings, _session
    from tensegrity.link.conformance.board import Board

    with virtual_board(tmp_path, tcp=False) as vb:
        board = Board(vb.device)
        board.open()
        try:
            real_answer, real_read = board.answer_to, board.read
            tries, held = [], []

            def impatient(frame, seq, msg_id, seconds=None):
                tries.append(seq)
                if len(tries) > 1:
                    return real_answer(frame, seq, msg_id)
                # the first: given up on after its info and identity, before its ack was read
                got = board.exchange(frame, lambda ms: any(m.name == "identity" for m in ms), 5)
                k = next(i for i, m in enumerate(got) if m.name == "identity") + 1
                held.extend(got[k:])  # read with the next try's answer, ahead of it
                return got[:k]

            def late_first():
                out = held[:]
                held.clear()
                return out + real_read()

            board.answer_to = impatient
            board.read = late_first
            _session(board, Settings())
            assert len(tries) == 2 and board.info["protocol"] == 1
        finally:
            board.close()
