# Under MicroPython: a fake link and a host speaking the firmware codec, for the board tests.
from array import array

from app import Board
from codec import Codec
from fakes import FakePWM
from links import Link
from motors import DRV8833, Motors


class FakeLink(Link):
    def __init__(self):
        self.inbox = bytearray()
        self.out = []

    def readinto(self, buf):
        n = min(len(buf), len(self.inbox))
        if not n:
            return None
        buf[:n] = self.inbox[:n]
        self.inbox = self.inbox[n:]
        return n

    def write(self, buf, n):
        self.out.append(bytes(buf[:n]))

    session = False  # True: another host connected (as a TCP link without a key says)

    def opened(self):
        new, self.session = self.session, False
        return 1 if new else 0


def sign(key, data):
    """The 6-byte tag of SPEC.md 7: HMAC-SHA256(key, data), first 48 bits."""
    import hashlib  # MicroPython's: a second implementation beside the firmware's hmac256

    k = bytes(key) + bytes(64 - len(key))
    inner = hashlib.sha256(bytes(b ^ 0x36 for b in k))
    inner.update(data)
    outer = hashlib.sha256(bytes(b ^ 0x5C for b in k))
    outer.update(inner.digest())
    return outer.digest()[:6]


class Host:
    """Encodes commands with the firmware codec, decodes what the board says."""

    def __init__(self):
        self.enc = Codec()
        self.got = []
        self.dec = Codec(self._on)
        self.vals = array("i", [0] * 24)

    def _on(self, c):
        self.got.append((c.spec.name, c.seq, list(c.vals[: c.spec.n])))

    def frame(self, msg_id, seq, values=(), version=1, key=None, link=1, counter=None, patch=None):
        """A command frame; signed (SPEC.md 7) with `key` as link `link`, its counter
        `counter` (by default one more than this host's last). `patch`: {offset: byte} set in
        the packet before it is signed (a malformed command, signed)."""
        for i in range(len(values)):
            self.vals[i] = values[i]
        n = self.enc.encode(msg_id, seq, self.vals)
        f = bytearray(self.enc.tx[:n])
        if version != 1 or key is not None or patch:  # rebuilt: another version, signed...
            pkt = bytearray(self.enc.txpkt[: 5 + self.enc.txpkt[4]])
            pkt[0] = version
            for off, b in (patch or {}).items():
                pkt[off] = b
            if key is not None:
                pkt[1] |= 1
                if counter is None:
                    counter = self.counter + 1
                self.counter = max(self.counter, counter)
                pkt += bytes([link]) + counter.to_bytes(6, "little")
                pkt += sign(key, pkt)
            pkt += bytes(4)
            from codec import _cobs_encode, _crc_put

            _crc_put(pkt, len(pkt) - 4)
            out = bytearray(300)
            f = out[: _cobs_encode(pkt, len(pkt), out)]
        return bytes(f)

    counter = 1000

    def read(self, link):
        for f in link.out:
            self.dec.feed(f)
        link.out.clear()
        got, self.got = self.got, []
        return got


def setup(start_ms=1000):
    pwms = [FakePWM() for _ in range(6)]
    motors = Motors([DRV8833(pwms[2 * i], pwms[2 * i + 1]) for i in range(3)], kick_ms=0)
    link = FakeLink()
    board = Board(link, motors, board_id=0x1234, name="tinypico", link_timeout_ms=250)
    board.poll(start_ms)
    return board, link, Host(), pwms


def poll_all(board, link, now_ms):
    """Poll until the board has read all the link holds (one poll reads a bounded amount)."""
    board.poll(now_ms)
    while link.inbox:
        board.poll(now_ms)
