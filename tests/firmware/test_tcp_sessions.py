"""TCP sessions on a board with a key (SPEC.md 4 and 7): a connection that cannot sign neither
stops the gait nor takes the link; the legitimate host, reconnecting, gets back in. The real
firmware on the strict virtual board, over real sockets."""

import socket
import time

from tensegrity.link import keys
from tensegrity.link.codec import Signer, StreamDecoder, encode

from tests.firmware.virtual import virtual_board, wait


class Peer:
    """One TCP connection to the board, with its decoder."""

    def __init__(self, port: int, signer: Signer | None = None) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=2)
        self.sock.settimeout(0.05)
        self.decoder = StreamDecoder()
        self.signer = signer
        self.seq = 0
        self.msgs: list = []
        self.closed = False

    def send(self, name: str, signed: bool = True, **values) -> int:
        self.seq = (self.seq + 1) & 0xFF
        signer = self.signer if signed else None
        self.sock.sendall(encode(name, self.seq, signer=signer, **values))
        return self.seq

    def pump(self, seconds: float = 0.1) -> list:
        end = time.monotonic() + seconds
        got = []
        while time.monotonic() < end:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                self.closed = True
                break
            if not data:
                self.closed = True
                break
            got += self.decoder.feed(data)
        self.msgs += got
        return got

    def answer(self, seq: int, seconds: float = 1.0):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for m in self.pump(0.05):
                if m.name in ("ack", "nack") and m.raw[0] == seq:
                    return m
            if self.closed:
                return None
        return None

    def close(self) -> None:
        self.sock.close()


def _keyed_board(tmp_path):
    key = keys.new_key()
    root = tmp_path / "board"
    root.mkdir()
    (root / "tensegrity.key").write_bytes(key)
    return key, virtual_board(tmp_path, tcp=True)


def _session(peer: Peer) -> None:
    seq = peer.send("get_info")
    a = peer.answer(seq)
    assert a is not None and a.name == "ack", a


def test_an_unauthenticated_connection_neither_stops_the_gait_nor_takes_the_link(tmp_path):
    key, board_cm = _keyed_board(tmp_path)
    with board_cm as board:
        host = Peer(board.tcp_port, Signer(key))
        _session(host)
        seq = host.send("set_speeds", m1=0.2, m2=0.2, m3=0.2, ttl_ms=5000)
        assert host.answer(seq).name == "ack"
        wait(lambda: all(board.energised()), 2.0, "the gait running")
        intruder = Peer(board.tcp_port)
        for name in ("get_info", "stop", "set_speeds"):
            values = {"m1": 1, "m2": 1, "m3": 1, "ttl_ms": 0} if name == "set_speeds" else {}
            seq = intruder.send(name, signed=False, **values)
            a = intruder.answer(seq)
            # answered on its own connection: refused, as SPEC.md 7 says
            assert a is not None and a.name == "nack" and a.raw[2] == 9, (name, a)
            hb = host.send("heartbeat", host_ms=1)
            assert host.answer(hb).name == "ack"  # the host keeps its link
            assert all(board.energised()), f"an unsigned {name} on a new connection moved a motor"
        assert any(m.name == "info" for m in intruder.msgs)  # public facts, as on serial
        assert not host.closed
        # a forged signature (another key) is no better
        forger = Peer(board.tcp_port, Signer(keys.new_key()))
        seq = forger.send("get_info")
        assert forger.answer(seq).raw[2] == 9
        hb = host.send("heartbeat", host_ms=2)
        assert host.answer(hb).name == "ack" and all(board.energised())
        seq = host.send("stop")
        assert host.answer(seq).name == "ack"
        for p in (host, intruder, forger):
            p.close()


def test_the_legitimate_host_gets_back_in_after_its_connection_broke(tmp_path):
    key, board_cm = _keyed_board(tmp_path)
    with board_cm as board:
        first = Peer(board.tcp_port, Signer(key))
        _session(first)
        seq = first.send("set_speeds", m1=0.2, m2=0.0, m3=0.0, ttl_ms=5000)
        assert first.answer(seq).name == "ack"
        # its link breaks without a goodbye (the socket stays open on the board's side): the
        # host connects again, and its first signed command takes the link and a session
        again = Peer(board.tcp_port, first.signer)
        again.seq = 200  # a host that reconnects may start its seq anywhere
        seq = again.send("get_info")
        a = again.answer(seq)
        assert a is not None and a.name == "ack", a
        wait(lambda: not any(board.energised()), 1.0, "the session stopping the old gait")
        first.pump(0.3)
        assert first.closed, "the old connection was not closed"
        seq = again.send("set_speeds", m1=0.2, m2=0.0, m3=0.0, ttl_ms=5000)
        assert again.answer(seq).name == "ack"
        telemetry = [m for m in again.pump(0.3) if m.name == "telemetry"]
        assert telemetry, "telemetry goes to the host that holds the link"
        seq = again.send("stop")
        assert again.answer(seq).name == "ack"
        again.close()


def test_without_a_key_a_new_connection_still_takes_over(tmp_path):
    # SPEC.md 4 for a board without a key: anyone may stop it, and a new host takes the link
    with virtual_board(tmp_path, tcp=True) as board:
        first = Peer(board.tcp_port)
        _session(first)
        seq = first.send("set_speeds", m1=0.2, m2=0.0, m3=0.0, ttl_ms=5000)
        assert first.answer(seq).name == "ack"
        second = Peer(board.tcp_port)
        _session(second)
        wait(lambda: not any(board.energised()), 1.0, "the new session stopping the gait")
        first.pump(0.3)
        assert first.closed
        second.close()


def _lost(msgs: list) -> int:
    """Frames lost on the way, from the gaps in the board's seq (SPEC.md 4)."""
    lost, newest = 0, None
    for m in msgs:
        if newest is not None:
            d = (m.seq - newest) % 256
            if 1 <= d <= 127:
                lost += d - 1
                newest = m.seq
        else:
            newest = m.seq
    return lost


def _gait_beside(host: Peer, board, seconds: float, newcomer_action) -> tuple[int, int]:
    """The host keeps a signed gait going (a set_speeds every 100 ms, as a trial does) for
    `seconds` while newcomer_action(k) runs between its commands: (acked, sent)."""
    acked = sent = 0
    k = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        seq = host.send("set_speeds", m1=0.2, m2=0.2, m3=0.2, ttl_ms=1000)
        sent += 1
        a = host.answer(seq, 0.2)
        acked += a is not None and a.name == "ack"
        newcomer_action(k)
        k += 1
        time.sleep(0.05)
    return acked, sent


def test_stray_bytes_from_a_newcomer_change_nothing_the_holder_sends(tmp_path):
    # each connection has its own decoder (SPEC.md 3 and 4): a newcomer's unfinished frame,
    # fragments without a delimiter or oversize runs never reach the holder's commands
    key, board_cm = _keyed_board(tmp_path)
    with board_cm as board:
        host = Peer(board.tcp_port, Signer(key))
        _session(host)
        frame = encode("heartbeat", 7, host_ms=1)
        patterns = {
            "one byte per 100 ms": lambda k: bytes([0x41 + k % 20]),
            "3-byte fragments": lambda k: frame[:3],
            "300-byte runs": lambda k: bytes([0x55]) * 300,
            "a frame's head, cut": lambda k: frame[: len(frame) - 2],
        }
        for what, chunk in patterns.items():
            intruder = Peer(board.tcp_port)

            def stray(k, chunk=chunk, intruder=intruder):
                intruder.sock.sendall(chunk(k))

            acked, sent = _gait_beside(host, board, 2.0, stray)
            assert acked == sent, f"{what}: {sent - acked} of {sent} signed set_speeds unanswered"
            assert all(board.energised()), f"{what}: the gait stopped"
            assert not [m for m in host.msgs if m.name == "fault" and m.raw[0] == 1], what
            intruder.close()
        seq = host.send("stop")
        assert host.answer(seq).name == "ack"
        host.close()


def test_a_newcomers_answers_do_not_take_the_holders_numbers(tmp_path):
    # the board numbers its frames per connection (SPEC.md 4): what it sends a newcomer is no
    # gap in the holder's seq, so that the holder's lost count means frames lost
    key, board_cm = _keyed_board(tmp_path)
    with board_cm as board:
        host = Peer(board.tcp_port, Signer(key))
        _session(host)
        intruder = Peer(board.tcp_port)
        host.msgs.clear()

        def unsigned(k):
            for _ in range(4):
                intruder.send("heartbeat", signed=False, host_ms=k)
            intruder.send("get_info", signed=False)
            intruder.pump(0.01)

        _gait_beside(host, board, 2.0, unsigned)
        host.pump(0.2)
        intruder.pump(0.3)
        answers = [m for m in intruder.msgs if m.name in ("nack", "info", "identity")]
        assert len(answers) > 50, "the newcomer was not answered"
        telemetry = [m for m in host.msgs if m.name == "telemetry"]
        assert len(telemetry) > 40
        assert _lost(host.msgs) == 0, f"the holder counts {_lost(host.msgs)} frames lost"
        assert _lost(intruder.msgs) == 0  # the newcomer's numbering is whole too
        seq = host.send("stop")
        assert host.answer(seq).name == "ack"
        host.close()
        intruder.close()


def test_no_connection_gets_telemetry_or_faults_before_it_authenticates(tmp_path):
    # SPEC.md 4 on a board with a key: a connection that has not authenticated holds nothing,
    # also when the holder's connection has closed, or none has held the link since boot
    key, board_cm = _keyed_board(tmp_path)
    with board_cm as board:
        early = Peer(board.tcp_port)  # the first connection after boot
        early.pump(1.0)
        assert not early.msgs, [m.name for m in early.msgs]
        early.close()
        host = Peer(board.tcp_port, Signer(key))
        _session(host)
        seq = host.send("set_speeds", m1=0.2, m2=0.0, m3=0.0, ttl_ms=5000)
        assert host.answer(seq).name == "ack"
        host.close()  # the holder goes, with its gait running: the board stops on link loss
        late = Peer(board.tcp_port)
        wait(lambda: not any(board.energised()), 2.0, "the link-loss stop")
        late.pump(1.5)
        seq = late.send("heartbeat", signed=False, host_ms=1)
        late.answer(seq)
        names = [m.name for m in late.msgs]
        assert "telemetry" not in names and "fault" not in names, names
        assert names == ["nack"], names  # its own command's answer, and nothing else
        # the host that comes back is told what it missed: the link loss
        back = Peer(board.tcp_port, Signer(key))
        _session(back)
        back.pump(0.3)
        faults = [m.raw[0] for m in back.msgs if m.name == "fault"]
        assert 1 in faults, [m.name for m in back.msgs]
        assert any(m.name == "telemetry" for m in back.msgs)
        back.close()
        late.close()


def test_a_key_file_cut_short_leaves_a_board_signed_by_a_key_nobody_has(tmp_path):
    # SPEC.md 7: a key file of another size (a write cut by a power loss) is never "no key":
    # the board runs the protocol, refuses everything, and tells each get_info why
    for size in (31, 0):
        root = tmp_path / f"k{size}" / "board"
        root.mkdir(parents=True)
        (root / "tensegrity.key").write_bytes(keys.new_key()[:size])
        with virtual_board(tmp_path / f"k{size}", tcp=True) as board:
            peer = Peer(board.tcp_port, Signer(keys.new_key()))
            seq = peer.send("get_info", signed=False)
            a = peer.answer(seq)
            assert a is not None and a.name == "nack" and a.raw[2] == 9, a
            names = [m.name for m in peer.msgs]
            assert names[:4] == ["info", "identity", "log", "nack"], names
            ident = next(m for m in peer.msgs if m.name == "identity").fields()
            assert ident["signing"] == 1
            log = next(m for m in peer.msgs if m.name == "log")
            assert log.raw[0] == 4 and f"holds {size} bytes" in log.tail, log.tail
            for signed in (True, False):
                seq = peer.send("set_speeds", signed=signed, m1=0.2, m2=0.2, m3=0.2, ttl_ms=500)
                a = peer.answer(seq)
                assert a is not None and a.name == "nack" and a.raw[2] == 9, (signed, a)
            peer.pump(0.3)
            assert not any(board.energised())
            assert not [m for m in peer.msgs if m.name == "telemetry"]
            peer.close()
