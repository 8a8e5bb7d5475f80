# HMAC-SHA256 (RFC 2104 over FIPS 180-4 SHA-256) that allocates nothing per message.
#
# MicroPython's hashlib makes a new hash object, a digest and a memoryview for every message
# (about 500 bytes a signed command, a collection every few seconds at the heartbeat's rate),
# and its objects cannot be copied, so the key's padded blocks would be hashed again each
# time. Here the key's inner and outer states are computed once; a message costs its own
# blocks and one outer block, in preallocated arrays, with the compression function in viper
# (native code on the ESP32's xtensawin and the RP2040's armv6m). Values are kept within 32
# bits by masking, so the same code runs where viper's words are 64 bits (the unix port).
from array import array

import micropython

# FIPS 180-4 4.2.2: the first 32 bits of the fractional parts of the cube roots of the first
# 64 primes (one string: a board compiling this module from source parses it for far less
# than 64 integer literals); then the mask (see above)
_K_HEX = (
    "428a2f98 71374491 b5c0fbcf e9b5dba5 3956c25b 59f111f1 923f82a4 ab1c5ed5 "
    "d807aa98 12835b01 243185be 550c7dc3 72be5d74 80deb1fe 9bdc06a7 c19bf174 "
    "e49b69c1 efbe4786 0fc19dc6 240ca1cc 2de92c6f 4a7484aa 5cb0a9dc 76f988da "
    "983e5152 a831c66d b00327c8 bf597fc7 c6e00bf3 d5a79147 06ca6351 14292967 "
    "27b70a85 2e1b2138 4d2c6dfc 53380d13 650a7354 766a0abb 81c2c92e 92722c85 "
    "a2bfe8a1 a81a664b c24b8b70 c76c51a3 d192e819 d6990624 f40e3585 106aa070 "
    "19a4c116 1e376c08 2748774c 34b0bcb5 391c0cb3 4ed8aa4a 5b9cca4f 682e6ff3 "
    "748f82ee 78a5636f 84c87814 8cc70208 90befffa a4506ceb bef9a3f7 c67178f2 "
)
_K = array("I", [0] * 65)
for _i in range(64):
    _K[_i] = int(_K_HEX[9 * _i : 9 * _i + 8], 16)
_K[64] = 0xFFFFFFFF
del _K_HEX
# FIPS 180-4 5.3.3: the initial hash value
_IV = array("I", (0x6A09E667, 0xBB67AE85, 0x3C6EF372, 0xA54FF53A, 0x510E527F, 0x9B05688C,
                  0x1F83D9AB, 0x5BE0CD19))


@micropython.viper
def _compress(h: ptr32, w: ptr32, k: ptr32, block: ptr8):
    """One SHA-256 block (64 bytes at block) into the state h (8 words); w: 64 words."""
    mask = uint(k[64])
    for t in range(16):
        i = t * 4
        w[t] = (uint(block[i]) << 24) | (uint(block[i + 1]) << 16) | (
            uint(block[i + 2]) << 8) | uint(block[i + 3])
    for t in range(16, 64):
        x = uint(w[t - 15]) & mask
        y = uint(w[t - 2]) & mask
        s0 = ((x >> 7) | (x << 25)) ^ ((x >> 18) | (x << 14)) ^ (x >> 3)
        s1 = ((y >> 17) | (y << 15)) ^ ((y >> 19) | (y << 13)) ^ (y >> 10)
        w[t] = uint(w[t - 16]) + s0 + uint(w[t - 7]) + s1
    a = uint(h[0]) & mask
    b = uint(h[1]) & mask
    c = uint(h[2]) & mask
    d = uint(h[3]) & mask
    e = uint(h[4]) & mask
    f = uint(h[5]) & mask
    g = uint(h[6]) & mask
    hh = uint(h[7]) & mask
    for t in range(64):
        s1 = ((e >> 6) | (e << 26)) ^ ((e >> 11) | (e << 21)) ^ ((e >> 25) | (e << 7))
        ch = (e & f) ^ ((e ^ mask) & g)
        t1 = hh + s1 + ch + (uint(k[t]) & mask) + (uint(w[t]) & mask)
        s0 = ((a >> 2) | (a << 30)) ^ ((a >> 13) | (a << 19)) ^ ((a >> 22) | (a << 10))
        maj = (a & b) ^ (a & c) ^ (b & c)
        hh = g
        g = f
        f = e
        e = (d + t1) & mask
        d = c
        c = b
        b = a
        a = (t1 + s0 + maj) & mask
    h[0] = uint(h[0]) + a
    h[1] = uint(h[1]) + b
    h[2] = uint(h[2]) + c
    h[3] = uint(h[3]) + d
    h[4] = uint(h[4]) + e
    h[5] = uint(h[5]) + f
    h[6] = uint(h[6]) + g
    h[7] = uint(h[7]) + hh


@micropython.viper
def _words(dst: ptr32, src: ptr32, n: int):
    for i in range(n):
        dst[i] = src[i]


@micropython.viper
def _fill(blk: ptr8, data: ptr8, off: int, n: int, pad: int):
    """blk[0:n] = data[off:off+n]; then, with pad, 0x80 and zeros to the end of the block."""
    for i in range(n):
        blk[i] = data[off + i]
    if pad:
        blk[n] = 0x80
        for i in range(n + 1, 64):
            blk[i] = 0


@micropython.viper
def _digest_to(out: ptr8, h: ptr32, n: int):
    """The state's first n words, big-endian, into out."""
    for i in range(n):
        v = uint(h[i])
        out[4 * i] = v >> 24
        out[4 * i + 1] = v >> 16
        out[4 * i + 2] = v >> 8
        out[4 * i + 3] = v


class Hmac:
    """HMAC-SHA256 with one key: digest(data, n) leaves the 32-byte MAC in `mac`."""

    def __init__(self, key):
        if len(key) > 64:
            raise ValueError("a key of at most 64 bytes")
        self._h = array("I", _IV)
        self._w = array("I", [0] * 64)
        self._blk = bytearray(64)
        self.mac = bytearray(32)
        self._inner = array("I", _IV)
        self._outer = array("I", _IV)
        for state, pad in ((self._inner, 0x36), (self._outer, 0x5C)):
            for i in range(64):
                self._blk[i] = (key[i] if i < len(key) else 0) ^ pad
            _compress(state, self._w, _K, self._blk)

    def digest(self, data, n):
        """HMAC(key, data[0:n]) into self.mac; nothing allocated."""
        h = self._h
        w = self._w
        blk = self._blk
        _words(h, self._inner, 8)
        off = 0
        while n - off >= 64:
            _fill(blk, data, off, 64, 0)
            _compress(h, w, _K, blk)
            off += 64
        r = n - off
        _fill(blk, data, off, r, 1)
        if r >= 56:  # no room for the length: one more block
            _compress(h, w, _K, blk)
            _fill(blk, data, 0, 0, 1)  # a block of zeros (0x80 at 0, taken back)
            blk[0] = 0
        bits = (64 + n) * 8  # the key's block, then the message
        blk[61] = bits >> 16
        blk[62] = (bits >> 8) & 0xFF
        blk[63] = bits & 0xFF
        _compress(h, w, _K, blk)
        _digest_to(blk, h, 8)  # the inner hash: the outer message
        _words(h, self._outer, 8)
        _fill(blk, blk, 0, 32, 1)
        blk[62] = 0x03  # (64 + 32) * 8 = 768 bits
        blk[63] = 0x00
        _compress(h, w, _K, blk)
        _digest_to(self.mac, h, 8)
