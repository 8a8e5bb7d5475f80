# The board codec of the strut-board protocol (protocol/SPEC.md), for MicroPython.
#
# Buffers are allocated once; decoding and encoding a frame allocate nothing in the steady state
# (the hot loops are viper functions over preallocated bytearrays). The message definitions come
# from schema.py, the same file the host imports.

from array import array

import micropython
import schema
from micropython import const

_VERSION = const(1)
_HEADER_LEN = const(5)
_CRC_LEN = const(4)
_SIG_LEN = const(13)  # signature trailer: link id, 48-bit counter, 48-bit tag (SPEC.md 7)
_FLAG_SIGNED = const(1)
_MAX_PACKET = const(277)
_MAX_FRAME = const(280)
_MAX_FIELDS = const(24)


# counters, in the order of the host's COUNTERS
C_FRAMES = const(0)
C_FRAMING = const(1)
C_SHORT = const(2)
C_CRC = const(3)
C_LENGTH = const(4)
C_VERSION = const(5)
C_FLAGS = const(6)
C_UNKNOWN = const(7)
C_RANGE = const(8)
C_OVERSIZE = const(9)
COUNTER_NAMES = ("frames", "framing", "short", "crc", "length", "version", "flags", "unknown",
                 "range", "oversize")

_CODE_SIZE = {"b": 1, "B": 1, "h": 2, "H": 2, "i": 4, "I": 4, "Q": 8}
_CODE_NUM = {"b": 0, "B": 1, "h": 2, "H": 3, "i": 4, "I": 5, "Q": 6}


def _make_table():
    t = array("I", [0] * 256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        t[i] = c
    return t


_TABLE = _make_table()


@micropython.viper
def _crc_check(buf, n: int) -> bool:
    # CRC-32 (IEEE, reflected, as binascii.crc32) of buf[0:n-4] against its LE trailer
    p = ptr8(buf)
    t = ptr32(_TABLE)
    c = uint(0xFFFFFFFF)
    i = 0
    m = n - 4
    while i < m:
        c = uint(t[(c ^ uint(p[i])) & 0xFF]) ^ (c >> 8)
        i += 1
    c = c ^ uint(0xFFFFFFFF)
    got = uint(p[m]) | (uint(p[m + 1]) << 8) | (uint(p[m + 2]) << 16) | (uint(p[m + 3]) << 24)
    return c == got


@micropython.viper
def _crc_put(buf, n: int):
    # append the CRC-32 of buf[0:n] at buf[n:n+4], little-endian
    p = ptr8(buf)
    t = ptr32(_TABLE)
    c = uint(0xFFFFFFFF)
    i = 0
    while i < n:
        c = uint(t[(c ^ uint(p[i])) & 0xFF]) ^ (c >> 8)
        i += 1
    c = c ^ uint(0xFFFFFFFF)
    p[n] = c & 0xFF
    p[n + 1] = (c >> 8) & 0xFF
    p[n + 2] = (c >> 16) & 0xFF
    p[n + 3] = (c >> 24) & 0xFF


@micropython.viper
def _cobs_decode(src, n: int, dst) -> int:
    # COBS-decode src[0:n] into dst; the decoded length, or -1 if it is not valid COBS
    s = ptr8(src)
    d = ptr8(dst)
    i = 0
    o = 0
    while i < n:
        code = s[i]
        if code == 0:
            return -1
        i += 1
        end = i + code - 1
        if end > n:
            return -1
        while i < end:
            b = s[i]
            if b == 0:
                return -1
            d[o] = b
            o += 1
            i += 1
        if code != 0xFF and i < n:
            d[o] = 0
            o += 1
    return o


@micropython.viper
def _cobs_encode(src, n: int, dst) -> int:
    # COBS-encode src[0:n] into dst and add the 0x00 delimiter; the frame length
    s = ptr8(src)
    d = ptr8(dst)
    code_at = 0
    o = 1
    code = 1
    i = 0
    while i < n:
        b = s[i]
        if b == 0:
            d[code_at] = code
            code_at = o
            o += 1
            code = 1
        else:
            d[o] = b
            o += 1
            code += 1
            if code == 0xFF and i + 1 < n:
                # a full block; canonical COBS (SPEC.md 1) opens the next one only if bytes follow
                d[code_at] = code
                code_at = o
                o += 1
                code = 1
        i += 1
    d[code_at] = code
    d[o] = 0
    return o + 1


@micropython.viper
def _find0(buf, i: int, n: int) -> int:
    p = ptr8(buf)
    while i < n:
        if p[i] == 0:
            return i
        i += 1
    return n


@micropython.viper
def _copy(dst, doff: int, src, span: int):
    # dst[doff:doff+n] = src[soff:soff+n] with span = soff << 16 | n (viper takes 4 arguments)
    d = ptr8(dst)
    s = ptr8(src)
    soff = span >> 16
    n = span & 0xFFFF
    i = 0
    while i < n:
        d[doff + i] = s[soff + i]
        i += 1


@micropython.viper
def _unpack(pkt, layout, limits, vals) -> int:
    # fields of pkt into vals (int32) by layout [n, code, off, ...]; codes b B h H i I Q = 0..6.
    # Returns -1, or the index of the first field out of its [low, high] in limits, which
    # holds them biased by 2**31 so that one unsigned compare serves signed and unsigned fields.
    p = ptr8(pkt)
    lay = ptr8(layout)
    lim = ptr32(limits)
    out = ptr32(vals)
    n = lay[0]
    k = 0
    while k < n:
        code = lay[1 + 2 * k]
        off = lay[2 + 2 * k]
        if code <= 1:
            v = p[off]
            if code == 0 and v >= 0x80:
                v -= 0x100
        elif code <= 3:
            v = p[off] | (p[off + 1] << 8)
            if code == 2 and v >= 0x8000:
                v -= 0x10000
        elif code <= 5:
            v = p[off] | (p[off + 1] << 8) | (p[off + 2] << 16) | (p[off + 3] << 24)
        else:
            v = 0
        if code <= 4:
            vb = (uint(v) + uint(0x80000000)) & uint(0xFFFFFFFF)
            if vb < uint(lim[2 * k]) or vb > uint(lim[2 * k + 1]):
                return k
        out[k] = v
        k += 1
    return -1


@micropython.viper
def _pack(pkt, layout, limits, vals) -> int:
    # vals (int32) into pkt by layout; -1, or the index of the first field out of range
    p = ptr8(pkt)
    lay = ptr8(layout)
    lim = ptr32(limits)
    src = ptr32(vals)
    n = lay[0]
    k = 0
    while k < n:
        code = lay[1 + 2 * k]
        off = lay[2 + 2 * k]
        v = src[k]
        if code <= 4:
            vb = (uint(v) + uint(0x80000000)) & uint(0xFFFFFFFF)
            if vb < uint(lim[2 * k]) or vb > uint(lim[2 * k + 1]):
                return k
        if code <= 5:
            p[off] = v & 0xFF
            if code >= 2:
                p[off + 1] = (v >> 8) & 0xFF
            if code >= 4:
                p[off + 2] = (v >> 16) & 0xFF
                p[off + 3] = (v >> 24) & 0xFF
        k += 1
    return -1


@micropython.viper
def _clamp(layout, limits, vals) -> int:
    # each field of vals to its [low, high] in place (the 64-bit one aside); how many changed
    lay = ptr8(layout)
    lim = ptr32(limits)
    out = ptr32(vals)
    n = lay[0]
    k = 0
    changed = 0
    while k < n:
        if lay[1 + 2 * k] <= 4:
            vb = (uint(out[k]) + uint(0x80000000)) & uint(0xFFFFFFFF)
            lo = uint(lim[2 * k])
            hi = uint(lim[2 * k + 1])
            if vb < lo:
                out[k] = int(lo - uint(0x80000000))
                changed += 1
            elif vb > hi:
                out[k] = int(hi - uint(0x80000000))
                changed += 1
        k += 1
    return changed


@micropython.viper
def _ascii_ok(buf, span: int) -> bool:
    p = ptr8(buf)
    i = span >> 16
    end = i + (span & 0xFFFF)
    while i < end:
        if p[i] < 0x20 or p[i] > 0x7E:  # printable ASCII only (SPEC.md 5)
            return False
        i += 1
    return True


@micropython.viper
def _utf8_ok(buf, span: int) -> bool:
    # strict UTF-8 (RFC 3629): no overlong forms, no surrogates, nothing above U+10FFFF; no NUL
    p = ptr8(buf)
    i = span >> 16
    end = i + (span & 0xFFFF)
    while i < end:
        c = p[i]
        if c < 0x80:
            if c == 0:
                return False
            i += 1
            continue
        if c < 0xC2 or c > 0xF4:
            return False
        n = 1 if c < 0xE0 else (2 if c < 0xF0 else 3)
        if i + n >= end:
            return False
        c1 = p[i + 1]
        lo = 0x80
        hi = 0xBF
        if c == 0xE0:
            lo = 0xA0
        elif c == 0xED:
            hi = 0x9F
        elif c == 0xF0:
            lo = 0x90
        elif c == 0xF4:
            hi = 0x8F
        if c1 < lo or c1 > hi:
            return False
        k = 2
        while k <= n:
            if (p[i + k] & 0xC0) != 0x80:
                return False
            k += 1
        i += n + 1
    return True


def _text_ok(buf, off, n, ascii_only):
    span = (off << 16) | n
    return _ascii_ok(buf, span) if ascii_only else _utf8_ok(buf, span)


class _Spec:
    # a schema entry compiled to a layout (codes and offsets) and limits, once at start
    def __init__(self, entry):
        self.msg_id = entry[0]
        self.name = entry[1]
        fields = entry[3]
        self.n = len(fields)
        self.layout = bytearray(1 + 2 * self.n)
        self.layout[0] = self.n
        self.limits = array("I", [0] * (2 * self.n))
        self.big_off = -1
        self.big_high = 0
        off = _HEADER_LEN
        for k in range(self.n):
            code = fields[k][1]
            self.layout[1 + 2 * k] = _CODE_NUM[code]
            self.layout[2 + 2 * k] = off
            if code == "Q":
                self.big_off = off
                self.big_high = fields[k][4]
            elif code == "I" and (fields[k][3], fields[k][4]) != (0, 0xFFFFFFFF):
                raise ValueError("a 32-bit field must span its type: _unpack does not check it")
            elif code != "I":
                self.limits[2 * k] = fields[k][3] + 0x80000000
                self.limits[2 * k + 1] = fields[k][4] + 0x80000000
            off += _CODE_SIZE[code]
        self.size = off - _HEADER_LEN
        tail = entry[4]
        self.tail_max = tail[1] if tail else -1
        self.tail_ascii = bool(tail) and tail[2] == "ascii"


SPECS = {}
for _m in schema.MESSAGES:
    SPECS[_m[0]] = _Spec(_m)
del _m


def _schema_hash():
    import sys

    import fingerprint

    h = fingerprint.schema_hash(schema.MESSAGES)
    del sys.modules["fingerprint"]  # its code is needed once
    import gc

    gc.collect()  # and its text: the heap is left as unfragmented as before
    return h


SCHEMA_HASH = _schema_hash()  # told in identity (SPEC.md 5)


def release_schema():
    """Free what the board no longer needs of schema.py once SPECS is built: the message
    table, its indexes and the error and fault texts (about 8 KB of a small board's heap)."""
    for name in ("MESSAGES", "BY_ID", "BY_NAME", "ERRORS", "FAULTS"):
        if hasattr(schema, name):
            delattr(schema, name)


class Stream:
    """One connection's side of the decoder: its unfinished frame and its counters. A board
    keeps one per connection (SPEC.md 3), so that what one host sends never changes what
    another's bytes mean."""

    def __init__(self):
        self.rx = bytearray(_MAX_FRAME)
        self.rn = 0
        self.discard = False
        self.counters = array("I", [0] * 10)

    def reset(self):
        """As new: a new connection's bytes start at a frame boundary, its counters at 0."""
        self.rn = 0
        self.discard = False
        c = self.counters
        for k in range(10):
            c[k] = 0


class Codec:
    """Streaming decoder and encoder. `handler(codec)` is called for each valid message.

    After a message: `msg_id`, `seq`, `flags`, `spec`, `vals` (raw field values), `tail_off` and
    `tail_len` (the variable-length tail, in `pkt`). `last_error` is a counter index.
    """

    def __init__(self, handler=None, error_handler=None):
        self.handler = handler
        # called with (codec, counter) for frames that passed the CRC but were refused
        # (version, flags, unknown id, length, range): seq and msg_id are set, so it can nack
        self.error_handler = error_handler
        self.stream = Stream()  # use() selects another connection's
        self.counters = self.stream.counters
        self.pkt = bytearray(_MAX_FRAME)
        self.tx = bytearray(_MAX_FRAME + 1)
        self.txpkt = bytearray(_MAX_PACKET)
        self.vals = array("i", [0] * _MAX_FIELDS)
        self.msg_id = 0
        self.seq = 0
        self.flags = 0
        self.spec = None
        self.tail_off = 0
        self.tail_len = 0
        self.sig_off = -1  # where a signed frame's trailer starts in pkt; -1 if unsigned
        self.last_error = 0
        self.big = 0  # a 64-bit field (info.board_id), decoded outside the zero-allocation path
        self.clamped = 0

    def use(self, stream):
        """Decode the next bytes fed as `stream`'s (a connection's own frame and counters)."""
        self.stream = stream
        self.counters = stream.counters

    def feed(self, data, n=-1):
        """Feed data[0:n] to the stream in use; returns the number of valid messages handled."""
        if n < 0:
            n = len(data)
        s = self.stream  # the handler may move it to another slot: these bytes stay its own
        got = 0
        i = 0
        while i < n:
            j = _find0(data, i, n)
            k = j - i
            if not s.discard:
                if s.rn + k > _MAX_FRAME - 1:
                    s.discard = True
                    s.rn = 0
                    s.counters[C_OVERSIZE] += 1
                    self.last_error = C_OVERSIZE
                else:
                    _copy(s.rx, s.rn, data, (i << 16) | k)
                    s.rn += k
            if j < n:
                if s.discard:
                    s.discard = False
                elif s.rn:
                    if self._frame(s):
                        got += 1
                s.rn = 0
            i = j + 1
        return got

    def _fail(self, c):
        self.counters[c] += 1
        self.last_error = c
        if c >= C_LENGTH and c != C_OVERSIZE and self.error_handler is not None:
            self.error_handler(self, c)
        return False

    def _frame(self, s):
        pkt = self.pkt
        n = _cobs_decode(s.rx, s.rn, pkt)
        if n < 0:
            return self._fail(C_FRAMING)
        if n < _HEADER_LEN + _CRC_LEN:
            return self._fail(C_SHORT)
        if not _crc_check(pkt, n):
            return self._fail(C_CRC)
        # bytes 0-3 mean the same in every version: version and flags are judged first, so
        # that a newer peer's frame gets nack 4 or 5, not a length error (SPEC.md 3)
        self.seq = pkt[2]
        self.msg_id = pkt[3]
        if pkt[0] != _VERSION:
            return self._fail(C_VERSION)
        if pkt[1] & ~_FLAG_SIGNED:
            return self._fail(C_FLAGS)
        signed = pkt[1] & _FLAG_SIGNED
        plen = pkt[4]
        if plen != n - _HEADER_LEN - _CRC_LEN - (_SIG_LEN if signed else 0):
            return self._fail(C_LENGTH)
        spec = SPECS.get(pkt[3])
        if spec is None:
            return self._fail(C_UNKNOWN)
        tail_ok = spec.tail_max >= 0 and spec.size <= plen <= spec.size + spec.tail_max
        if plen != spec.size and not tail_ok:
            return self._fail(C_LENGTH)
        if _unpack(pkt, spec.layout, spec.limits, self.vals) >= 0:
            return self._fail(C_RANGE)
        if spec.big_off >= 0:
            self.big = int.from_bytes(pkt[spec.big_off:spec.big_off + 8], "little")
            if self.big > spec.big_high:
                return self._fail(C_RANGE)
        self.sig_off = _HEADER_LEN + plen if signed else -1
        self.tail_off = _HEADER_LEN + spec.size
        self.tail_len = plen - spec.size
        if self.tail_len and not _text_ok(pkt, self.tail_off, self.tail_len, spec.tail_ascii):
            return self._fail(C_RANGE)
        self.flags = pkt[1]
        self.spec = spec
        self.counters[C_FRAMES] += 1
        if self.handler is not None:
            self.handler(self)
        return True

    def encode(self, msg_id, seq, vals, tail=None, clamp=False):
        """Encode a message from raw values (an int32 array) into self.tx; the frame length.

        Raises ValueError for an unknown id or a value out of range: no frame is made then.
        With clamp, values out of range are set to the nearest limit instead (measurements:
        a saturated reading is still a reading); `clamped` counts the fields that were.
        """
        spec = SPECS.get(msg_id)
        if spec is None:
            raise ValueError("unknown message id")
        if clamp:
            self.clamped = (self.clamped + _clamp(spec.layout, spec.limits, vals)) & 0x3FFFFFFF
        p = self.txpkt
        if _pack(p, spec.layout, spec.limits, vals) >= 0:
            raise ValueError("field out of range")
        if spec.big_off >= 0:
            b = self.big.to_bytes(8, "little")
            for q in range(8):
                p[spec.big_off + q] = b[q]
        plen = spec.size
        if tail is not None:
            t = len(tail)
            if t > spec.tail_max:
                raise ValueError("tail too long")
            _copy(p, _HEADER_LEN + plen, tail, t)
            plen += t
        p[0] = _VERSION
        p[1] = 0  # the board signs nothing it sends (SPEC.md 7)
        p[2] = seq & 0xFF
        p[3] = msg_id
        p[4] = plen
        _crc_put(p, _HEADER_LEN + plen)
        return _cobs_encode(p, _HEADER_LEN + plen + _CRC_LEN, self.tx)
