"""Rules of SPEC.md 4 for TCP, where more than one host can connect: each connection has its own
decoder and its own numbering, a connection that has not authenticated (on a board with a key)
holds nothing, and who takes the link over, when, and with what."""

from __future__ import annotations

import time

import serial
from tensegrity_protocol import schema

from ..codec import encode
from .board import Board, Peer, Violation, describe, show
from .registry import Settings, rule

_HB = 0x03
_INFO = 0x04
_AUTH = schema.ERR_AUTH
#: what a board may send a connection that has not authenticated: the answers to its commands
_ANSWERS = ("ack", "nack", "info", "identity")


def _lost(seqs: list[int]) -> int:
    """Frames lost, from the gaps in a connection's seq (SPEC.md 4's count)."""
    lost = 0
    for a, b in zip(seqs, seqs[1:], strict=False):
        d = (b - a) & 0xFF
        if 1 <= d <= 127:
            lost += d - 1
    return lost


def _running(board: Board, what: str) -> None:
    m = board.motors(0.1)
    if m is not None and not any(m):
        raise Violation(f"{what} stopped the holder's gait")


def _old_closed(board: Board, seconds: float = 0.5) -> bool:
    """Whether the board closed the kit's own connection within `seconds`."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            board.read()
        except serial.SerialException:
            return True
    return False


def _reconnect(board: Board) -> None:
    """The kit's own connection again, holding the link (its signed get_info)."""
    board.close()
    board.open()
    board.session()


def _only_answers(peer: Peer) -> None:
    others = [describe(m) for m in peer.msgs if m.name not in _ANSWERS]
    if others:
        raise Violation(f"a newcomer that has not authenticated got {', '.join(others[:4])}")


@rule(
    "tcp.own_decoder",
    "3, 4",
    "a newcomer's bytes (a cut frame, fragments, oversize runs) never change the holder's",
    "key+tcp",
)
def own_decoder(board: Board, s: Settings) -> int:
    board.gentle(ttl_ms=4000)
    head = encode("heartbeat", 9, host_ms=0)
    stray = {
        "a frame cut before its end": head[:-3],
        "one stray byte": b"\x41",
        "3-byte fragments": head[:3] * 5,
        "a 300-byte run": b"\x55" * 300,
    }
    peer = Peer(board.url)
    try:
        for what, data in stray.items():
            peer.send(data)
            peer.pump(0.05)  # the board reads it before the holder's next frame
            try:
                board.heartbeat_after(b"")
            except Violation as v:
                raise Violation(f"after {what} on a newcomer's connection, {v}") from None
            _running(board, f"{what} on a newcomer's connection")
        peer.send(head[:-3])  # it leaves in the middle of a frame
        peer.close()
        time.sleep(0.05)
        peer = Peer(board.url)  # the next newcomer starts at a frame boundary
        seq = 11
        a = peer.ask(encode("heartbeat", seq, host_ms=0), seq, _HB)
        if a is None or a.name != "nack" or a.raw[2] != _AUTH:
            raise Violation(
                f"a newcomer's first frame, after another left in the middle of one, got "
                f"{show(a)}, not nack 9: a new connection's decoder starts empty"
            )
    finally:
        peer.close()
        board.stop()
    return len(stray) + 1


@rule(
    "tcp.numbering",
    "4",
    "a newcomer's answers go to it, numbered on its own from 0; the holder's seq has no gap",
    "key+tcp",
)
def numbering(board: Board, s: Settings) -> int:
    first = Peer(board.url)  # a newcomer before: the next one's numbering is its own all the same
    try:
        first.ask(encode("heartbeat", 1, host_ms=0), 1, _HB)
        first.pump(0.1)
    finally:
        first.close()
    _only_answers(first)
    time.sleep(0.05)
    peer = Peer(board.url)
    try:
        board.drain(0.05)
        board.seq_log.clear()
        board.exchange_log.clear()
        asked = 0
        for k in range(12):
            seq = k + 1
            name = "get_info" if k % 4 == 0 else "heartbeat"
            values = {"host_ms": k} if name == "heartbeat" else {}
            a = peer.ask(encode(name, seq, **values), seq, schema.BY_NAME[name][0])
            if a is None or a.name != "nack" or a.raw[2] != _AUTH:
                raise Violation(f"a newcomer's unsigned {name} got {show(a)} on its connection")
            asked += 1
            board.drain(0.1)  # 1.2 s in all: fault 8 (once a second) comes in it, to the holder
        peer.pump(0.2)
        board.drain(0.1)
    finally:
        peer.close()
    _only_answers(peer)
    names = [m.name for m in peer.msgs]
    if names.count("info") < 3 or names.count("identity") < 3:
        raise Violation(
            f"3 refused get_info on a newcomer's connection brought it {names.count('info')} "
            f"info and {names.count('identity')} identity, not 3 of each"
        )
    to_holder = [m.name for kind, m in board.exchange_log if kind == "got"]
    if "info" in to_holder or "identity" in to_holder:
        raise Violation("the info or identity a newcomer asked for went to the holder")
    seqs = [m.seq for m in peer.msgs]
    if seqs != [(seqs[0] + i) & 0xFF for i in range(len(seqs))] or seqs[0] != 0:
        raise Violation(
            f"the board numbered its {len(seqs)} frames to a new connection {seqs[:12]}: "
            "each connection's numbering is its own, from 0 (SPEC.md 4)"
        )
    lost = _lost(board.seq_log)
    if lost >= max(3, len(seqs) // 3):
        raise Violation(
            f"the holder's seq lost {lost} frames while the board sent a newcomer {len(seqs)}: "
            "the newcomer's frames take the holder's numbers"
        )
    return asked


@rule(
    "tcp.no_holder",
    "4, 7",
    "while nobody holds the link, a connection that has not authenticated gets nothing unasked",
    "key+tcp",
)
def no_holder(board: Board, s: Settings) -> int:
    board.close()  # the kit's own connection goes: nobody holds the link now
    time.sleep(0.1)  # for the board to see it close
    try:
        peer = Peer(board.url)
        try:
            got = peer.pump(0.6)
            if got:
                raise Violation(
                    "a connection that has not authenticated got "
                    f"{', '.join(sorted({m.name for m in got}))} while nobody held the link"
                )
            seq = 5
            a = peer.ask(encode("heartbeat", seq, host_ms=0), seq, _HB)
            if a is None or a.name != "nack" or a.raw[2] != _AUTH:
                raise Violation(f"an unsigned heartbeat got {show(a)}, expected nack 9")
            peer.pump(0.3)
            others = [describe(m) for m in peer.msgs if m is not a]
            if others:
                raise Violation(
                    f"a connection that has not authenticated got {', '.join(others[:4])} "
                    "beside the answer to its command"
                )
        finally:
            peer.close()
    finally:
        board.open()
    return 1


@rule(
    "tcp.takeover",
    "4, 7",
    "a newcomer's first signed command takes the link whatever its seq; the old one is closed",
    "key+tcp",
)
def takeover(board: Board, s: Settings) -> int:
    board.gentle(ttl_ms=4000)
    peer = Peer(board.url)
    try:
        seq = (board.seq - 40) & 0xFF  # older than the holder's last, new all the same
        a = peer.ask(encode("heartbeat", seq, signer=board.signer, host_ms=0), seq, _HB)
        if a is None or a.name != "ack":
            raise Violation(
                f"a newcomer's first signed command (a heartbeat, its seq 40 behind the "
                f"holder's) got {show(a)}, not ack: it opens a session, new whatever its seq"
            )
        _session_moved(board, peer, a, "a newcomer that authenticated")
    finally:
        peer.close()
        _reconnect(board)
    return 1


@rule(
    "tcp.new_host",
    "4",
    "without a key, a new connection takes the link and a session at once, whatever its seq",
    "tcp+no key",
)
def new_host(board: Board, s: Settings) -> int:
    board.gentle(ttl_ms=4000)
    peer = Peer(board.url)
    try:
        seq = (board.seq - 40) & 0xFF
        a = peer.ask(encode("heartbeat", seq, host_ms=0), seq, _HB)
        if a is None or a.name != "ack":
            raise Violation(
                f"a new connection's first command (a heartbeat, its seq 40 behind the old "
                f"host's) got {show(a)}, not ack: a new session's first command is new"
            )
        _session_moved(board, peer, a, "a new connection")
        seqs = [m.seq for m in peer.msgs]
        if seqs[0] != 0:
            raise Violation(f"the board numbered a new connection's frames from {seqs[0]}, not 0")
    finally:
        peer.close()
        _reconnect(board)
    return 1


def _session_moved(board: Board, peer: Peer, a, who: str) -> None:
    """After `who` took the link (its command answered `a`): telemetry goes to it, and the
    first after the answer shows the old gait stopped (a later one could show a link-loss
    stop instead), and the kit's own connection is closed."""
    peer.pump(0.3)
    after = [m for m in peer.msgs if m.name == "telemetry" and 1 <= (m.seq - a.seq) & 0xFF < 128]
    if not after:
        raise Violation(f"{who} holds the link but gets no telemetry")
    if any(after[0].raw[12:15]):
        raise Violation(f"the session of {who} did not stop the old host's gait")
    if not _old_closed(board):
        raise Violation(f"the old host's connection was not closed when {who} took the link")
