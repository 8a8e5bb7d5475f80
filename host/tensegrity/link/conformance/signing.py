"""Rules of SPEC.md 7 (signed commands), of TCP sessions on a board with a key, and the rules
that need a reboot (the counter floor kept across resets, the first command after boot)."""

from __future__ import annotations

import struct
import time

from cobs import cobs
from tensegrity_protocol import schema

from ..codec import Signer, encode, encode_raw
from .board import GENTLE, Board, Peer, Violation, answer, show, wire, with_crc
from .registry import Settings, given_frames, rule

_HB = 0x03
_AUTH = schema.ERR_AUTH
_TELLING_MS = 1500  # the least uptime before a reboot that tells a restart from none


def _refused(board: Board, frame: bytes, seq: int, msg_id: int, what: str) -> None:
    a = board.ask(frame, seq, msg_id)
    if a is None or a.name != "nack" or a.raw[2] != _AUTH:
        raise Violation(f"{what} got {show(a)}, expected nack 9", frame)


def _running(board: Board, what: str) -> None:
    m = board.motors(0.1)
    if m is not None and not any(m):
        raise Violation(f"{what} stopped the motors")


def _still(board: Board, what: str) -> None:
    m = board.motors(0.1)
    if m is not None and any(m):
        board.stop()
        raise Violation(f"motors at {m} after {what}")


@rule("signing.unsigned", "7", "unsigned commands get nack 9 and do nothing, stop included", "key")
def unsigned(board: Board, s: Settings) -> int:
    if board.identity is not None and not board.identity["signing"]:
        raise Violation("the board says it takes unsigned commands (identity signing 0)")
    seq = board.next_seq()
    frame = encode("set_speeds", seq, m1=GENTLE, m2=0.0, m3=0.0, ttl_ms=300)
    _refused(board, frame, seq, 0x01, "an unsigned set_speeds")
    _still(board, "an unsigned set_speeds")
    board.gentle(ttl_ms=3000)
    try:
        for name in ("stop", "get_info", "reset_odometry"):
            board.heartbeat_after(b"")  # signed: keeps the gait alive (refusals do not)
            seq = board.next_seq()
            frame = encode(name, seq)
            got = board.answer_to(frame, seq, schema.BY_NAME[name][0])
            a = answer(got, seq, schema.BY_NAME[name][0])
            if a is None or a.name != "nack" or a.raw[2] != _AUTH:
                raise Violation(f"an unsigned {name} got {show(a)}, expected nack 9", frame)
            if name == "get_info" and [m.name for m in got][:2] != ["info", "identity"]:
                raise Violation("a refused get_info was not answered info and identity first")
            board.heartbeat_after(b"")
            _running(board, f"an unsigned {name}")
    finally:
        board.stop()
    return 4


@rule("signing.tags", "7", "a tag not made with the board's key, or changed, is nack 9", "key")
def tags(board: Board, s: Settings) -> int:
    from hypothesis import strategies as st
    from tensegrity_protocol import strategies as ps

    n = 0
    wrong = Signer(bytes(b ^ 0x5A for b in board.signer.key), link_id=board.signer.link_id)
    own = board.signer
    board.signer = wrong
    try:
        frame, seq = board.packet(0x01, struct.pack("<hhhH", int(GENTLE * 32767), 0, 0, 300))
    finally:
        board.signer = own
    _refused(board, frame, seq, 0x01, "a set_speeds signed with another key")
    _still(board, "a set_speeds signed with another key")
    n += 1
    for i in range(6):  # each byte of the tag
        good, seq = board.packet(_HB, struct.pack("<I", i))
        p = bytearray(cobs.decode(good[:-1]))
        p[-5 - i] ^= 0x01  # the tag ends 4 bytes before the packet's end
        _refused(board, wire(with_crc(bytes(p[:-4]))), seq, _HB, f"tag byte {5 - i} changed")
        n += 1
    frame, seq = board.packet(_HB, struct.pack("<I", 9), tag=bytes(6))
    _refused(board, frame, seq, _HB, "a tag of zeros")

    def check(b: Board, drawn) -> None:
        frame, mutated = drawn
        if mutated == frame:
            return
        before = b.heartbeat_after(mutated)
        if any(m.name == "ack" for m in before):
            raise Violation("a mutated signed frame was acked", mutated)

    gentle = st.integers(-int(GENTLE * 32767), int(GENTLE * 32767))
    signed = st.builds(
        lambda seq, m1, m2, m3, ttl: encode_raw(
            "set_speeds", seq, {"m1": m1, "m2": m2, "m3": m3, "ttl_ms": ttl}, signer=board.signer
        ),
        st.integers(0, 255),
        gentle,
        gentle,
        gentle,
        st.integers(1, 300),
    )
    strategy = signed.flatmap(lambda f: st.tuples(st.just(f), ps.mutations(f)))
    n += 1 + given_frames(board, strategy, check, s)
    board.stop()
    return n


@rule("signing.counters", "7", "a counter not above the link's last and the floor is nack 9", "key")
def counters(board: Board, s: Settings) -> int:
    frame, seq = board.packet(_HB, struct.pack("<I", 1))
    a = board.ask(frame, seq, _HB)
    if a is None or a.name != "ack":
        raise Violation(f"a signed heartbeat got {show(a)}", frame)
    last = board.signer.last
    _refused(board, frame, seq, _HB, "the same signed frame again (a replay)")
    for c, what in ((last, "the last counter again"), (last - 1, "one below the last")):
        f, q = board.packet(_HB, struct.pack("<I", 2), counter=c)
        _refused(board, f, q, _HB, f"a new frame with {what}")
    f, q = board.packet(_HB, struct.pack("<I", 4), counter=board.signer.counter())
    a = board.ask(f, q, _HB)
    if a is None or a.name != "ack":
        raise Violation(f"a fresh counter after those got {show(a)}", f)
    return 4


def _floor(board: Board) -> int:
    """counter_floor, from the identity a get_info brings (a new session)."""
    board.session()
    if board.identity is None:
        raise Violation("get_info brought no identity (SPEC.md 5: new in 1.1)")
    return int(board.identity["counter_floor"])


@rule("signing.links", "7", "a ninth link id forgets the quietest and raises the floor", "key")
def links(board: Board, s: Settings) -> int:
    first = None
    for k in range(9):
        lid = 100 + k
        f, q = board.packet(_HB, struct.pack("<I", k), link_id=lid)
        a = board.ask(f, q, _HB)
        if a is None or a.name != "ack":
            raise Violation(f"a signed heartbeat on link id {lid} got {show(a)}", f)
        if first is None:
            first = (f, q)
    # the board tracks 8 ids: one was forgotten, and nothing it sent may come back
    _refused(board, first[0], first[1], _HB, "the first link's frame again, after 9 link ids")
    if _floor(board) < board.signer.last - (1 << 40):
        raise Violation("identity's counter_floor lies far below the counters just taken")
    return 10


@rule("signing.floor_told", "5, 7", "identity's counter_floor is the highest counter taken", "key")
def floor_told(board: Board, s: Settings) -> int:
    board.heartbeat_after(b"")
    last = board.signer.last
    floor = _floor(board)
    if floor < last:
        raise Violation(
            f"identity says counter_floor {floor}, below the counter {last} the board just took: "
            "a host that lagged would be refused without knowing why"
        )
    return 1


@rule("signing.fault8", "7", "refusals are reported by fault 8 at most once a second", "key")
def fault8(board: Board, s: Settings) -> int:
    time.sleep(1.05)  # since any earlier fault 8
    board.faults.clear()
    for _ in range(20):
        board.write(encode("heartbeat", board.next_seq(), host_ms=0))
        board.drain(0.02)
    board.drain(0.3)
    at = [f.raw[1] for f in board.faults if f.raw[0] == schema.FAULT_AUTH]  # board_ms
    if not at:
        raise Violation("20 refused commands brought no fault 8")
    gaps = [(b - a) & 0x3FFFFFFF for a, b in zip(at, at[1:], strict=False)]
    if any(g < 990 for g in gaps):
        raise Violation(
            f"20 refused commands brought {len(at)} fault 8, {min(gaps)} ms apart (board_ms): "
            "at most one a second"
        )
    return 1


@rule(
    "signing.tcp", "4, 7", "a TCP newcomer that cannot sign neither stops nor takes over", "key+tcp"
)
def tcp_newcomer(board: Board, s: Settings) -> int:
    board.gentle(ttl_ms=4000)
    peers = []
    try:
        for what, signer in (("unsigned", None), ("wrongly signed", Signer(bytes(32), 1))):
            peer = Peer(board.url)
            peers.append(peer)
            for name in ("get_info", "stop"):
                seq = 7
                a = peer.ask(encode(name, seq, signer=signer), seq, schema.BY_NAME[name][0])
                if a is not None and a.name == "ack":
                    raise Violation(f"a {what} {name} on a new TCP connection was acked")
                board.heartbeat_after(b"")  # the host that holds the link is still heard
                _running(board, f"a {what} {name} on a new TCP connection")
    except OSError as e:
        raise Violation(f"the holder's link broke after a newcomer connected: {e}") from e
    finally:
        for p in peers:
            p.sock.close()
        board.stop()
    return 4


def _reboot(board: Board, s: Settings) -> None:
    """Reboot the board and wait until it answers again, acting on nothing meanwhile (the
    probe is an unknown message id: nack 1, which no seq rule sees). The board's uptime
    before it is kept: the rule's next session checks that the board did restart. A board
    that restarted a moment ago is given 1.5 s first: an uptime that small cannot tell a
    restart from none within the check's leeway."""
    up = board.uptime()
    if up is not None and up[0] < _TELLING_MS:
        board.pump_until(lambda: False, (_TELLING_MS - up[0]) / 1000.0)
        up = board.uptime()
    board.before_reboot = (up, time.monotonic())
    board.faults.clear()  # what the session after it is told: see _check_rebooted
    board.close()
    s.reboot()
    end = time.monotonic() + 15.0
    opened = False
    while time.monotonic() < end:
        try:
            if not opened:
                board.open(timeout_s=max(end - time.monotonic(), 0.1))
                opened = True
            frame, seq = board.packet(0x7F, b"", sign=False)
            if board.ask(frame, seq, 0x7F, 0.3) is not None:
                board.drain(0.1)
                return
        except OSError:  # pyserial's SerialException too: the port (or TCP server) not back yet
            if opened:
                board.close()
            opened = False
            time.sleep(0.2)
    raise Violation("the board did not answer within 15 s of the reboot")


_CAUSES = (2, 3, 4, 5)  # machine.reset_cause() of a restart that is not a power-on


def _restart_faults(board: Board, kind: str | None) -> None:
    """What the session after --reboot was told of the restart (SPEC.md 4): nothing after a
    power-on; fault 2 after a watchdog reset; fault 9 after another reset, its low byte the
    cause (never 1, power-on) and its high byte 0 (no task failed: the kit rebooted it). With
    `kind` unknown, only what no reboot may be told is refused."""
    board.drain(0.1)  # the session's pending faults come after its ack
    told = [f for f in board.faults if f.raw[0] in (schema.FAULT_WATCHDOG_RESET, 9)]
    if len(told) > 1:
        raise Violation(f"one reboot was told {len(told)} times: {[f.raw[0] for f in told]}")
    if kind == "power" and told:
        raise Violation(
            f"the session after a power cycle got fault {told[0].raw[0]} (detail "
            f"{told[0].raw[2]:#06x}): a power-on is no fault (if --reboot resets the board "
            "rather than cutting its power, say --reboot-kind reset)"
        )
    if kind == "reset" and not told:
        raise Violation(
            "the session after machine.reset() got no fault 9 (nor 2, as an RP2040 tells "
            "it): a reset nobody asked for through the protocol is told (SPEC.md 4)"
        )
    for f in told:
        if f.raw[0] != 9:
            continue
        cause, task = f.raw[2] & 0xFF, f.raw[2] >> 8
        if cause == 1:
            raise Violation("the session after a power-on got fault 9: a power-on is no fault")
        if cause not in _CAUSES:
            raise Violation(f"fault 9's detail {f.raw[2]:#06x}: its low byte is no reset cause")
        if task:
            raise Violation(f"fault 9 says task {task - 1} gave up, but the kit rebooted it")


def _check_rebooted(board: Board, s: Settings) -> None:
    """The board's uptime (telemetry's board_ms, in the session just opened) started again
    at the reboot: a --reboot command that reboots nothing fails its rules, never passes them."""
    assert board.before_reboot is not None, "_check_rebooted without _reboot"
    _restart_faults(board, s.reboot_kind)
    before, asked_at = board.before_reboot
    now = board.uptime()
    if now is None:
        raise Violation("no telemetry in the session after the reboot: its uptime is unknown")
    board_ms, at = now
    since_ms = (at - asked_at) * 1000.0
    if before is not None:
        went_on = before[0] + (at - before[1]) * 1000.0
        # a board that restarted has counted at most the time since the command; one that
        # did not, all of it since the uptime read before it (one second's leeway each way)
        backwards = board_ms < before[0]  # the uptime started again
        if not backwards and (board_ms > went_on - 1000.0 or board_ms > since_ms + 1000.0):
            raise Violation(
                f"the board did not reboot: its uptime went on from {before[0]} ms to "
                f"{board_ms} ms across the --reboot command ({since_ms / 1000:.1f} s); check "
                "the command reboots this board"
            )
    elif board_ms > since_ms + 1000.0:
        raise Violation(
            f"the board did not reboot: its uptime is {board_ms} ms, {since_ms / 1000:.1f} s "
            "after the --reboot command; check the command reboots this board"
        )


def _peek_floor(board: Board) -> int:
    """The floor, from the identity an unsigned get_info brings (refused: nothing acted on);
    the kit's signer counts on from it."""
    seq = board.next_seq()
    got = board.answer_to(encode("get_info", seq), seq, 0x04)
    ids = [m.fields() for m in got if m.name == "identity"]
    if not ids:
        raise Violation("a refused get_info was not answered identity (SPEC.md 7)")
    floor = int(ids[-1]["counter_floor"])
    board.signer.raise_to(floor)
    return floor


@rule(
    "reboot.floor", "7", "a reboot reopens no replay window; the floor moves little", "key+reboot"
)
def reboot_floor(board: Board, s: Settings) -> int:
    frame, seq = board.packet(_HB, struct.pack("<I", 11))
    a = board.ask(frame, seq, _HB)
    if a is None or a.name != "ack":
        raise Violation(f"a signed heartbeat got {show(a)}", frame)
    _reboot(board, s)
    _refused(board, frame, seq, _HB, "a command taken before the reboot, again")
    _peek_floor(board)
    board.session()  # the first command acted on after the boot
    _check_rebooted(board, s)
    taken = board.signer.last
    _reboot(board, s)
    floor = _peek_floor(board)
    board.session()
    _check_rebooted(board, s)
    if floor - taken > (1 << 16):
        raise Violation(
            f"one command after a boot, then a reboot: the floor moved {floor - taken} past it, "
            f"more than 2^16; a board that reboots often would lock its hosts out (SPEC.md 7)"
        )
    return 2


@rule("reboot.first_seq", "4.2", "the first command after boot is new whatever its seq", "reboot")
def reboot_first_seq(board: Board, s: Settings) -> int:
    n = 0
    # seqs that a board which kept its last seq, or started from 0, would drop as older
    for last, first in ((60, 190), (200, 130)):
        seq = last
        got = board.answer_to(encode("get_info", seq, signer=board.signer), seq, 0x04)
        if show(answer(got, seq, 0x04)) != "ack":
            raise Violation(f"get_info (seq {seq}) got {show(answer(got, seq, 0x04))}")
        board.seq = seq
        _reboot(board, s)
        if board.signs:
            _peek_floor(board)
        frame = encode("heartbeat", first, signer=board.signer, host_ms=0)
        a = board.ask(frame, first, _HB)
        if a is None or a.name != "ack":
            raise Violation(
                f"the first command after a reboot (seq {first}; {last} before it) got "
                f"{show(a)}, not ack",
                frame,
            )
        board.seq = first
        board.session()
        _check_rebooted(board, s)
        n += 1
    return n


_FIRST_R = 1 << 16  # SPEC.md 7: the first reservation after each boot
_LAST_R = 1 << 27  # and the largest
_FAR_AHEAD = 4 * 3600 * 100_000  # 4 hours of a host's 10-us clock


@rule(
    "reboot.reservation",
    "7",
    "each boot reserves 2^16 first, then twice the last, up to 2^27",
    "key+reboot",
)
def reservation(board: Board, s: Settings) -> int:
    # after a boot, commands whose counters each just pass the last reservation make the board
    # write a new one each: 2^16, 2^17, ..., 2^27, 2^27 (13 writes); after the next reboot the
    # floor is the last counter plus the last reservation. The 13 writes move the board's floor
    # about an hour ahead of this host's clock, which a host makes up from identity (SPEC.md 7,
    # up to 12 hours): where the floor is already 4 hours ahead (the kit run often), only the
    # first 4 are made (seconds ahead), which shows the doubling but not its cap
    _reboot(board, s)
    counter = max(_peek_floor(board), board.signer.last) + 1
    writes = 13 if counter < board.signer.clock() + _FAR_AHEAD else 4
    step = _FIRST_R
    for k in range(writes):
        frame, seq = board.packet(_HB, struct.pack("<I", k), counter=counter)
        a = board.ask(frame, seq, _HB)
        if a is None or a.name != "ack":
            raise Violation(f"a signed heartbeat (counter {counter}) got {show(a)}", frame)
        if not board.signer.raise_to(counter):
            raise AssertionError("the kit's counters ran past what a host may jump to")
        if k < writes - 1:
            counter += step + 1  # past the reservation this one made
            step = min(step * 2, _LAST_R)
    _reboot(board, s)
    floor = _peek_floor(board)
    board.session()
    _check_rebooted(board, s)
    if floor != counter + step:
        ahead = floor - counter
        raise Violation(
            f"after {writes} reservations and a reboot the floor is the last counter + {ahead}, "
            f"not + 2^{step.bit_length() - 1}: each reservation after a boot is twice the "
            "last, from 2^16, up to 2^27"
        )
    return writes
