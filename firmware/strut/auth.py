# Signed commands (protocol/SPEC.md 7): HMAC-SHA256 (RFC 2104) over hashlib.sha256, a counter
# per link id that must only grow, and a counter floor kept in flash so that a reboot does not
# reopen a replay window.
#
# A board with the file `tensegrity.key` (32 bytes, written by `tensegrity flash`) acts only on
# commands signed with it. Checking a command allocates nothing: the MAC is computed in
# preallocated state (hmac256.py), and counters stay 6-byte little-endian strings (48 bits are
# a heap object on a 32-bit port) compared byte by byte. Only the rare paths allocate: the
# floor's write to flash (a few times a boot, then once per RESERVE), a ninth link, and what
# identity reports.

from time import ticks_diff

from hmac256 import Hmac
from micropython import const

KEY_PATH = "tensegrity.key"
FLOOR_PATH = "tensegrity.ctr"  # and FLOOR_PATH + ".b": see Floor
_KEY_LEN = const(32)
_TAG_LEN = const(6)
_MAX_LINKS = const(8)
# the floor is written ahead of the counters it covers. After each boot the first reservation
# is small (RESERVE_FIRST: 0.66 s of a host's 10-us clock) and each next one twice the last, up
# to RESERVE (22 minutes): a board that reboots often moves the floor ahead of the host's clock
# by 0.66 s a boot, which the clock makes up while the board restarts (a reservation of 2**27
# each boot locked a host out after 32 quick reboots), while one that runs long writes flash
# once per 22 minutes of commands (13 writes in its first 45 minutes)
RESERVE_FIRST = 1 << 16
RESERVE = 1 << 27
_COUNTER_MAX = (1 << 48) - 1

OK = 0
UNSIGNED = 1
BAD_TAG = 2
REPLAYED = 3


def load_key(path=KEY_PATH):
    """The board's key, or None (no file: the board takes unsigned commands, as in 1.0). A
    file of another size raises ValueError: see Auth's `why`."""
    try:
        with open(path, "rb") as f:
            key = f.read()
    except OSError:
        return None
    if len(key) != _KEY_LEN:
        raise ValueError("%s holds %d bytes, a key is %d" % (path, len(key), _KEY_LEN))
    return key


# The counter floor in flash, crash-safe on littlefs and FAT alike (SPEC.md 7).
#
# Two files, `path` (A) and `path` + ".b" (B), each "V\nV\n": the value twice, so that a
# file cut short, or one a bad sector changed, does not read as a smaller floor. A new value
# goes to the file that does not hold the newest (B when neither does), in place, never by a
# rename: MicroPython's rename on FAT removes the target first, and a cut between the two left
# no floor at all. A cut mid-write spoils only the file being written; the other still holds
# the last value written, which covers every counter acted on (it is written before acting).
# The floor is the newest valid value. No valid value while A exists is a lost floor (A only
# ever goes bad by corruption): the board then refuses every command (Auth's `why`). No file,
# or a spoilt B alone (the first write of a new key, cut), is a key no command was taken with:
# 0. A is also read as 1.3's file, "V\n", whole.
class Floor:
    def __init__(self, path=FLOOR_PATH, files=None):
        self.paths = (path, path + ".b")
        self.files = files  # None: the board's own; tests give one that cuts the power
        self.lost = False

    def _text(self, path):
        if self.files is not None:
            return self.files.read(path)
        try:
            with open(path) as f:
                return f.read()
        except OSError:
            return None

    def _parse(self, text, old_form):
        if text is None:
            return None
        lines = text.split("\n")
        if len(lines) == 3 and lines[2] == "" and lines[0] == lines[1] and lines[0].isdigit():
            return int(lines[0])
        if old_form and len(lines) == 2 and lines[1] == "" and lines[0].isdigit():
            return int(lines[0])
        return -1

    def read(self):
        """The floor (0: none yet); sets `lost` when the files hold none that can be trusted."""
        a = self._parse(self._text(self.paths[0]), True)
        b = self._parse(self._text(self.paths[1]), False)
        self._values = [a, b]
        best = max(a if a is not None else -1, b if b is not None else -1)
        self.lost = best < 0 and a is not None
        return max(best, 0)

    def write(self, value):
        a, b = self._values
        valid_a = a is not None and a >= 0
        valid_b = b is not None and b >= 0
        k = 1 if valid_a and (not valid_b or b <= a) else (0 if valid_b else 1)
        text = "%d\n%d\n" % (value, value)
        if self.files is not None:
            self.files.write(self.paths[k], text)
        else:
            with open(self.paths[k], "w") as f:
                f.write(text)
        self._values[k] = value


def _cmp(a, ai, b, bi):
    """Compare the 48-bit little-endian counters a[ai:ai+6] and b[bi:bi+6]: -1, 0 or 1."""
    for i in range(5, -1, -1):
        x = a[ai + i]
        y = b[bi + i]
        if x != y:
            return -1 if x < y else 1
    return 0


def _to_int(b, i=0):
    return int.from_bytes(bytes(b[i : i + 6]), "little")


def _put(b, i, value):
    for k in range(6):
        b[i + k] = (value >> (8 * k)) & 0xFF


class Auth:
    """A board's key and replay state. With key None and `why` (its key file is not a key: a
    write cut short), a board with a key nobody holds, never an unsigned one (SPEC.md 7):
    every command is refused, and each get_info is told why in a log frame; so too with a
    lost floor (Floor)."""

    def __init__(self, key, floor_path=FLOOR_PATH, why=None, files=None):
        self.hmac = None if key is None else Hmac(key)
        self.why = why
        self.store = Floor(floor_path, files)
        self._floor = bytearray(6)  # no counter at or below it is accepted
        self._reserved = bytearray(6)  # what the flash holds: counters up to it need no write
        self.floor = self.store.read()
        if self.store.lost and why is None:
            self.why = (
                "the counter floor in %s is unreadable: every command is refused until "
                "tensegrity flash writes a new key" % self.store.paths[0]
            )
        self.reserved = self.floor
        self.step = RESERVE_FIRST  # the next reservation, ahead of the counter that needs it
        # per link: its id, then the last counter accepted from it (6 bytes); _links in use
        self._last = bytearray(7 * _MAX_LINKS)
        self._links = 0
        self.refused = 0
        self._fault_ms = None

    # the counters as integers, for what is rare: identity, tests, the floor file
    @property
    def floor(self):
        return _to_int(self._floor)

    @floor.setter
    def floor(self, value):
        _put(self._floor, 0, value)

    @property
    def reserved(self):
        return _to_int(self._reserved)

    @reserved.setter
    def reserved(self, value):
        _put(self._reserved, 0, value)

    def last(self):
        """{link id: the last counter accepted from it}"""
        return {self._last[7 * j]: _to_int(self._last, 7 * j + 1) for j in range(self._links)}

    def forget_links(self):
        """As after a reboot: only the floor is left."""
        self._links = 0

    def _write_floor(self, value):
        self.store.write(value)

    def check(self, pkt, sig_off):
        """OK, or why the command in pkt is refused (UNSIGNED, BAD_TAG, REPLAYED)."""
        if sig_off < 0:
            return UNSIGNED
        if self.hmac is None or self.store.lost:
            return BAD_TAG  # no key to check it with, or no floor to keep: nothing is taken
        mac = self.hmac.mac
        self.hmac.digest(pkt, sig_off + 7)
        diff = 0
        for i in range(_TAG_LEN):  # all six bytes, whatever the first differing one
            diff |= mac[i] ^ pkt[sig_off + 7 + i]
        if diff:
            return BAD_TAG
        link = pkt[sig_off]
        at = sig_off + 1  # the counter in the packet
        last = self._last
        slot = -1
        for j in range(self._links):
            if last[7 * j] == link:
                slot = j
                break
        if slot >= 0:
            if _cmp(pkt, at, last, 7 * slot + 1) <= 0:
                return REPLAYED
        if _cmp(pkt, at, self._floor, 0) <= 0:
            return REPLAYED
        if _cmp(pkt, at, self._reserved, 0) > 0:
            # persist before acting: after a reset no counter up to here is taken again
            reserved = min(_to_int(pkt, at) + self.step, _COUNTER_MAX)
            self._write_floor(reserved)
            self.reserved = reserved
            self.step = min(self.step * 2, RESERVE)
        if slot < 0:
            if self._links < _MAX_LINKS:
                slot = self._links
                self._links += 1
            else:
                # forget the quietest link; the floor rises to its counter, so nothing it
                # sent can come back
                slot = 0
                for j in range(1, self._links):
                    if _cmp(last, 7 * j + 1, last, 7 * slot + 1) < 0:
                        slot = j
                if _cmp(last, 7 * slot + 1, self._floor, 0) > 0:
                    for k in range(6):
                        self._floor[k] = last[7 * slot + 1 + k]
            last[7 * slot] = link
        for k in range(6):
            last[7 * slot + 1 + k] = pkt[at + k]
        return OK

    def highest(self):
        """The counter a host must exceed on every link: told in identity (SPEC.md 7)."""
        h = self.floor
        for c in self.last().values():
            h = max(h, c)
        return h

    def refuse(self, board, c):
        """A command not signed with the board's key, or replayed: nothing is done, not even a
        session opened; a get_info learns who the board is (so that a host finds its key).
        Answered nack 9; reported by fault 8 at most once a second, however many come."""
        self.refused = (self.refused + 1) & 0xFFFF
        if c.msg_id == 0x04:  # get_info
            board._send_info()
            if self.why is not None:
                board.log(4, self.why, reply=True)
        board._answer(False, c.seq, c.msg_id, 9)  # schema.ERR_AUTH
        now = board.now_ms
        if self._fault_ms is None or ticks_diff(now, self._fault_ms) >= 1000:
            self._fault_ms = now
            board.fault(8, self.refused)  # schema.FAULT_AUTH
