"""The command rules over a hostile channel: drops, corruption, duplicates, reordering, timeouts.

Host: tensegrity.link.session.CommandSender (stop-and-wait, retries with the same seq).
Board: the firmware's SeqFilter, behind the host's stream decoder. Invariant: the board acts on
no corrupted frame and on no command twice or out of order.
"""

import sys
from pathlib import Path

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule
from tensegrity.link.codec import StreamDecoder, encode
from tensegrity.link.session import CommandSender, LinkTimeout

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "firmware" / "strut"))
from seqfilter import ACT, REACK, SeqFilter  # noqa: E402


class Link(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.now = 0.0
        self.sender = CommandSender(ack_timeout_s=0.1, retries=3)
        self.to_board: list[bytes] = []
        self.to_host: list[bytes] = []
        self.board_rx = StreamDecoder()
        self.host_rx = StreamDecoder()
        self.filter = SeqFilter()
        self.board_seq = 0
        self.sent: dict[int, tuple] = {}  # seq -> the command's fields, as sent
        self.acted: list[tuple] = []  # (count, fields) acted on by the board
        self.count = 0
        self.completed = 0
        self.gave_up = 0

    # the host
    @precondition(lambda self: self.sender.pending is None)
    @rule(m=st.integers(-32767, 32767))
    def send_command(self, m):
        self.count += 1
        fields = dict(m1=m / 32767, m2=0.0, m3=0.0, ttl_ms=self.count % 60000)
        frame = self.sender.send("set_speeds", self.now, **fields)
        self.sent[self.sender.pending[0]] = (self.count, m)
        self.to_board.append(frame)

    @rule()
    def time_passes(self):
        self.now += 0.05
        try:
            frame = self.sender.poll(self.now)
        except LinkTimeout:
            self.gave_up += 1
            return
        if frame is not None:
            self.to_board.append(frame)

    # the channel, both ways
    @rule(data=st.data(), to_board=st.booleans())
    def drop(self, data, to_board):
        q = self.to_board if to_board else self.to_host
        if q:
            q.pop(data.draw(st.integers(0, len(q) - 1)))

    @rule(data=st.data(), to_board=st.booleans())
    def corrupt(self, data, to_board):
        q = self.to_board if to_board else self.to_host
        if q:
            i = data.draw(st.integers(0, len(q) - 1))
            frame = bytearray(q[i])
            j = data.draw(st.integers(0, len(frame) - 2))
            frame[j] ^= data.draw(st.integers(1, 255))
            q[i] = bytes(frame)

    @rule(data=st.data(), to_board=st.booleans())
    def duplicate(self, data, to_board):
        q = self.to_board if to_board else self.to_host
        if q:
            q.insert(data.draw(st.integers(0, len(q))), q[data.draw(st.integers(0, len(q) - 1))])

    @rule(data=st.data(), to_board=st.booleans())
    def reorder(self, data, to_board):
        q = self.to_board if to_board else self.to_host
        if len(q) >= 2:
            i = data.draw(st.integers(0, len(q) - 2))
            q[i], q[i + 1] = q[i + 1], q[i]

    # delivery
    @rule()
    def deliver_to_board(self):
        if not self.to_board:
            return
        for msg in self.board_rx.feed(self.to_board.pop(0)):
            verdict = self.filter.check(msg.seq)
            if verdict == ACT:
                self.filter.acted(msg.seq)
                self.acted.append((msg.seq, msg.raw))
            if verdict in (ACT, REACK):
                self.to_host.append(
                    encode("ack", self.board_seq, acked_seq=msg.seq, acked_id=msg.msg_id)
                )
                self.board_seq = (self.board_seq + 1) & 0xFF

    @rule()
    def deliver_to_host(self):
        if not self.to_host:
            return
        for msg in self.host_rx.feed(self.to_host.pop(0)):
            if self.sender.on_message(msg) == "acked":
                self.completed += 1

    @invariant()
    def acts_only_on_what_was_sent_once_and_in_order(self):
        counts = []
        for seq, raw in self.acted:
            count, m = self.sent[seq]
            # the frame acted on is exactly the one sent (not corrupted into another)
            assert raw[0] == m and raw[3] == count % 60000
            counts.append(count)
        assert counts == sorted(set(counts)), f"acted twice or out of order: {counts}"

    @invariant()
    def a_completed_command_was_acted_on(self):
        assert self.completed <= len(self.acted)


Link.TestCase.settings = settings(max_examples=150, stateful_step_count=60, deadline=None)
TestLink = Link.TestCase
