"""The host's side of the command rules (protocol/SPEC.md 4): one command at a time, acked,
retried with the same seq (and, when signing, a fresh counter: SPEC.md 7). Pure logic: the
caller moves the bytes and reads the clock."""

from __future__ import annotations

from typing import Any

from tensegrity_protocol.schema import ERR_AUTH, ERRORS

from .. import TensegrityError
from .codec import SPECS_BY_NAME, Message, Signer, encode

ACK_TIMEOUT_S = 0.1
RETRIES = 3


class LinkError(TensegrityError):
    """Base of the link's errors."""


class LinkTimeout(LinkError):
    """A command got no answer after all its retries."""


class CommandRefused(LinkError):
    """The board answered nack."""

    def __init__(self, name: str, error: int, text: str) -> None:
        super().__init__(f"the board refused {name}: {text} (error {error})")
        self.name = name
        self.error = error
        #: the messages that came with the refusal, where the caller collects them
        self.seen: list[Message] = []


class AuthRefused(CommandRefused):
    """The board takes signed commands only, and refused this one (nack 9)."""


class CommandSender:
    """Numbers commands, matches answers to them, says when to retry."""

    def __init__(
        self,
        ack_timeout_s: float = ACK_TIMEOUT_S,
        retries: int = RETRIES,
        first_seq: int = 0,
        signer: Signer | None = None,
    ) -> None:
        if ack_timeout_s <= 0:
            raise ValueError(f"ack_timeout_s must be > 0, got {ack_timeout_s!r}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries!r}")
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self.seq = first_seq & 0xFF
        #: signs every frame sent (each try anew: a board refuses a counter it has seen)
        self.signer = signer
        self.pending: tuple[int, str, bytes] | None = None
        self._fields: dict[str, Any] = {}
        self._sent_at = 0.0
        self._wait_s = ack_timeout_s
        self._tries = 0
        self.retransmissions = 0

    def send(
        self, name: str, now_s: float, answer_within_s: float | None = None, **fields: Any
    ) -> bytes:
        """The frame of a new command; the previous one must have been answered.

        `answer_within_s`: for a command the board answers when it is done (calibrate_imu),
        how long to wait before the first retry instead of the usual ack timeout."""
        if self.pending is not None:
            raise LinkError(f"{self.pending[1]} (seq {self.pending[0]}) is still unanswered")
        frame = encode(name, self.seq, signer=self.signer, **fields)
        self.pending = (self.seq, name, frame)
        self._fields = fields
        self.seq = (self.seq + 1) & 0xFF
        self._sent_at = now_s
        self._tries = 0
        self._wait_s = self.ack_timeout_s if answer_within_s is None else answer_within_s
        return frame

    def abandon(self) -> None:
        """Give up the pending command (its wait was cut short by an error or Ctrl-C): a late
        answer to it is ignored, and the next command can be sent."""
        self.pending = None

    def on_message(self, msg: Message) -> str | None:
        """'acked' or 'nacked' when msg answers the pending command, else None."""
        if self.pending is None or msg.name not in ("ack", "nack"):
            return None
        acked_seq, acked_id = msg.raw[0], msg.raw[1]
        seq, name, _ = self.pending
        if acked_seq != seq or acked_id != SPECS_BY_NAME[name].msg_id:
            return None  # an answer to an older try, or to something else
        self.pending = None
        if msg.name == "nack":
            error = msg.raw[2]
            kind = AuthRefused if error == ERR_AUTH else CommandRefused
            raise kind(name, error, ERRORS.get(error, f"error code {error}, unknown to this host"))
        return "acked"

    def poll(self, now_s: float) -> bytes | None:
        """The frame to send again if the answer is overdue; LinkTimeout after the last retry."""
        if self.pending is None or now_s - self._sent_at < self._wait_s:
            return None
        if self._tries >= self.retries:
            seq, name, _ = self.pending
            self.pending = None
            raise LinkTimeout(f"no answer to {name} (seq {seq}) after {self.retries} retries")
        self._tries += 1
        self.retransmissions += 1
        self._sent_at = now_s
        self._wait_s = self.ack_timeout_s
        seq, name, frame = self.pending
        if self.signer is not None:
            frame = encode(name, seq, signer=self.signer, **self._fields)
            self.pending = (seq, name, frame)
        return frame
