# Runs under MicroPython: the firmware codec behind a line protocol on stdin/stdout, so that the
# host's tests can put cases to the real interpreter.
#   F <hex>     feed bytes; answers {"msgs": [...], "counters": {...}}
#   E <json>    encode {"name", "seq", "raw": {...}}; answers {"hex": ...} or {"error": ...}
#   R [<key>]   a fresh codec (with a key: signed messages say if their tag is the key's); {}
#   C <hex>     COBS-encode bytes with the firmware's encoder; answers {"hex": ...}
#   A <key> <hex>  a fresh board Auth with key: its verdict on each command in the stream
import binascii
import json
import sys

import auth
import codec
import schema

_BY_NAME = {}
for _m in schema.MESSAGES:
    _BY_NAME[_m[1]] = _m

out = []


def on_message(c):
    entry = schema.BY_ID[c.msg_id]
    raw = {}
    for k in range(len(entry[3])):
        name, code = entry[3][k][0], entry[3][k][1]
        v = c.vals[k]
        if code == "I":
            v = v & 0xFFFFFFFF
        elif code == "Q":
            v = c.big
        raw[name] = v
    tail = entry[4]
    if tail is not None:
        data = bytes(c.pkt[c.tail_off : c.tail_off + c.tail_len])
        raw[tail[0]] = data.decode("utf-8")
    msg = {"name": entry[1], "seq": c.seq, "flags": c.flags, "raw": raw}
    if c.sig_off >= 0:
        p = c.pkt
        o = c.sig_off
        msg["signature"] = {"link_id": p[o], "counter": int.from_bytes(p[o + 1 : o + 7], "little")}
        if pads is not None:
            pads.digest(p, o + 7)
            msg["signature"]["valid"] = bytes(pads.mac[:6]) == bytes(p[o + 7 : o + 13])
    out.append(msg)


pads = None


class Judge:
    NAMES = ("ok", "unsigned", "bad tag", "replayed")

    def __init__(self, board_auth):
        self.auth = board_auth
        self.verdicts = []

    def on_message(self, c):
        self.verdicts.append(self.NAMES[self.auth.check(c.pkt, c.sig_off)])


def set_key(hexkey):
    global pads
    if not hexkey:
        pads = None
        return
    a = auth.Auth(binascii.unhexlify(hexkey), "/tmp/mp_codec_server.ctr")
    pads = a.hmac


cd = codec.Codec(on_message)


def counters():
    d = {}
    for i in range(len(codec.COUNTER_NAMES)):
        d[codec.COUNTER_NAMES[i]] = cd.counters[i]
    return d


def encode(req):
    entry = _BY_NAME.get(req["name"])
    if entry is None:
        return {"error": "unknown message"}
    from array import array

    vals = array("i", [0] * 24)
    raw = req["raw"]
    for k in range(len(entry[3])):
        name, code = entry[3][k][0], entry[3][k][1]
        v = raw[name]
        if code == "Q":
            cd.big = v
            v = 0
        elif code == "I":
            if v < 0 or v > 0xFFFFFFFF:
                return {"error": "field out of range"}
            if v >= 0x80000000:
                v -= 0x100000000
        elif v < -0x80000000 or v > 0x7FFFFFFF:
            return {"error": "field out of range"}
        vals[k] = v
    tail = None
    if entry[4] is not None:
        tail = raw.get(entry[4][0], "").encode("utf-8")
    try:
        n = cd.encode(entry[0], req["seq"], vals, tail)
    except ValueError as e:
        return {"error": str(e)}
    return {"hex": binascii.hexlify(bytes(cd.tx[:n])).decode()}


while True:
    line = sys.stdin.readline()
    if not line:
        break
    if line.endswith("\n"):
        line = line[:-1]
    if line.startswith("F "):
        data = binascii.unhexlify(line[2:])
        out = []
        cd.feed(data)
        print(json.dumps({"msgs": out, "counters": counters()}))
    elif line.startswith("E "):
        print(json.dumps(encode(json.loads(line[2:]))))
    elif line == "R" or line.startswith("R "):
        cd = codec.Codec(on_message)
        set_key(line[2:])
        print("{}")
    elif line.startswith("C "):
        data = binascii.unhexlify(line[2:])
        buf = bytearray(len(data) + len(data) // 254 + 2)
        n = codec._cobs_encode(data, len(data), buf)
        print(json.dumps({"hex": binascii.hexlify(bytes(buf[:n])).decode()}))
    elif line.startswith("A "):
        hexkey, data = line[2:].split(" ")
        import os

        try:
            os.remove("/tmp/mp_codec_server_a.ctr")
        except OSError:
            pass
        judge = Judge(auth.Auth(binascii.unhexlify(hexkey), "/tmp/mp_codec_server_a.ctr"))
        codec.Codec(judge.on_message).feed(binascii.unhexlify(data))
        print(json.dumps({"verdicts": judge.verdicts}))
    else:
        print(json.dumps({"error": "bad request"}))
