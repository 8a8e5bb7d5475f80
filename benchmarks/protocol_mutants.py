"""Mutant firmwares: this project's firmware with one deliberate bug each, a bug a real
implementation of SPEC.md could have, for measuring the conformance kit
(benchmarks/protocol_mutation.py). None of this ships: each mutant is an edit applied to a copy
of the firmware on a virtual board's filesystem.

Each mutant names the kit rule meant to catch it (any rule's FAIL kills it), the file and the
exact text it changes, and the boards it runs on: "plain" (USB serial, no key), "key" (USB
serial, signed commands), "tcp" (TCP, signed) or "tcp-plain" (TCP, no key). UNOBSERVABLE lists
what the kit cannot see through the protocol, and why.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mutant:
    name: str
    rule: str  # the kit rule meant to catch it
    file: str  # under firmware/strut/
    old: str
    new: str
    modes: tuple[str, ...] = ("plain",)
    why: str = ""


MUTANTS: list[Mutant] = [
    # SPEC.md 1-3: the receive order, in the board's codec
    Mutant(
        "framing errors not counted",
        "telemetry.dropped",
        "codec.py",
        "            return self._fail(C_FRAMING)",
        "            return False",
    ),
    Mutant(
        "short packets not counted",
        "telemetry.dropped",
        "codec.py",
        "            return self._fail(C_SHORT)",
        "            return False",
    ),
    Mutant(
        "a framing error swallows the next frame",
        "framing.resync",
        "codec.py",
        "        if n < 0:\n            return self._fail(C_FRAMING)",
        "        if n < 0:\n            s.discard = True\n            return self._fail(C_FRAMING)",
    ),
    Mutant(
        "a final 0x01 block refused",
        "framing.cobs",
        "codec.py",
        "        if code == 0:\n            return -1\n        i += 1",
        "        if code == 0 or (code == 1 and i == n - 1):\n"
        "            return -1\n        i += 1",
    ),
    Mutant(
        "a final full block adds a zero",
        "framing.cobs",
        "codec.py",
        "        if code != 0xFF and i < n:",
        "        if code != 0xFF and i < n or code == 0xFF and i == n:",
    ),
    Mutant(
        "a calibration's retry answered at once",
        "busy",
        "app.py",
        "            if self.calib_seq == c.seq:\n                return",
        "            if False:\n                return",
    ),
    Mutant(
        "a 9-byte packet is short",
        "short",
        "codec.py",
        "        if n < _HEADER_LEN + _CRC_LEN:",
        "        if n <= _HEADER_LEN + _CRC_LEN:",
    ),
    Mutant(
        "CRC not checked",
        "crc",
        "codec.py",
        "        if not _crc_check(pkt, n):",
        "        if False:",
    ),
    Mutant(
        "CRC compared on 24 bits",
        "crc",
        "codec.py",
        "    return c == got",
        "    return (c & 0xFFFFFF) == (got & 0xFFFFFF)",
    ),
    Mutant(
        "another version dropped without nack 4",
        "refusals.version",
        "codec.py",
        "            return self._fail(C_VERSION)",
        "            return False",
    ),
    Mutant(
        "version 2 taken as 1",
        "refusals.version",
        "codec.py",
        "        if pkt[0] != _VERSION:",
        "        if pkt[0] > 2:",
    ),
    Mutant(
        "flags checked before the version",
        "refusals.order",
        "codec.py",
        "        if pkt[0] != _VERSION:\n            return self._fail(C_VERSION)\n"
        "        if pkt[1] & ~_FLAG_SIGNED:\n            return self._fail(C_FLAGS)",
        "        if pkt[1] & ~_FLAG_SIGNED:\n            return self._fail(C_FLAGS)\n"
        "        if pkt[0] != _VERSION:\n            return self._fail(C_VERSION)",
    ),
    Mutant(
        "a value out of range answered nack 2",
        "refusals.random",
        "app.py",
        "    C_RANGE: schema.ERR_OUT_OF_RANGE,",
        "    C_RANGE: schema.ERR_BAD_LENGTH,",
    ),
    Mutant(
        "only flag bit 7 checked",
        "refusals.flags",
        "codec.py",
        "        if pkt[1] & ~_FLAG_SIGNED:",
        "        if pkt[1] & 0x80:",
    ),
    Mutant(
        "a length byte below the packet's taken",
        "refusals.header_length",
        "codec.py",
        "        if plen != n - _HEADER_LEN - _CRC_LEN - (_SIG_LEN if signed else 0):",
        "        if plen > n - _HEADER_LEN - _CRC_LEN - (_SIG_LEN if signed else 0):",
    ),
    Mutant(
        "unknown ids answered nack 2",
        "refusals.unknown",
        "codec.py",
        "            return self._fail(C_UNKNOWN)",
        "            return self._fail(C_LENGTH)",
    ),
    Mutant(
        "a payload too long taken",
        "refusals.payload_length",
        "codec.py",
        "        if plen != spec.size and not tail_ok:",
        "        if plen < spec.size and not tail_ok:",
    ),
    Mutant(
        "one past a field's high end taken",
        "refusals.range",
        "codec.py",
        "            if vb < uint(lim[2 * k]) or vb > uint(lim[2 * k + 1]):\n"
        "                return k\n        out",
        "            if vb < uint(lim[2 * k]) or vb > uint(lim[2 * k + 1]) + 1:\n"
        "                return k\n        out",
    ),
    Mutant(
        "one below a field's low end taken",
        "refusals.range",
        "codec.py",
        "            if vb < uint(lim[2 * k]) or vb > uint(lim[2 * k + 1]):\n"
        "                return k\n        out",
        "            if vb + 1 < uint(lim[2 * k]) or vb > uint(lim[2 * k + 1]):\n"
        "                return k\n        out",
    ),
    Mutant(
        "a frame of 279 bytes is oversize",
        "framing.longest",
        "codec.py",
        "                if s.rn + k > _MAX_FRAME - 1:",
        "                if s.rn + k > _MAX_FRAME - 2:",
        ("key",),
    ),
    Mutant(
        "oversize runs not counted",
        "telemetry.dropped",
        "codec.py",
        "                    s.counters[C_OVERSIZE] += 1",
        "                    s.counters[C_OVERSIZE] += 0",
    ),
    # SPEC.md 3-4 in the board
    Mutant(
        "a board-to-host id answered nack 3",
        "refusals.unknown",
        "app.py",
        "            self._answer(False, c.seq, msg_id, schema.ERR_UNKNOWN_MSG)",
        "            self._answer(False, c.seq, msg_id, schema.ERR_OUT_OF_RANGE)",
    ),
    Mutant(
        "a retried set_speeds acted on again",
        "seq.retry",
        "app.py",
        "        if verdict == REACK:",
        "        if verdict == REACK and msg_id != _SET_SPEEDS:",
    ),
    Mutant(
        "a retry always acked",
        "seq.nack_retry",
        "app.py",
        "            err = self.answer_error",
        "            err = 0",
    ),
    Mutant(
        "d = 127 dropped",
        "seq.window",
        "seqfilter.py",
        "        if d < 128:",
        "        if d < 127:",
    ),
    Mutant(
        "d = 128 taken as new",
        "seq.window",
        "seqfilter.py",
        "        if d < 128:",
        "        if d <= 128:",
    ),
    Mutant(
        "get_info through the seq filter",
        "seq.window",
        "app.py",
        "        verdict = ACT if msg_id == _GET_INFO else self.filter.check(c.seq)",
        "        verdict = self.filter.check(c.seq)",
    ),
    Mutant(
        "after boot the last seq is 0",
        "reboot.first_seq",
        "seqfilter.py",
        "        self.last = -1",
        "        self.last = 0",
    ),
    Mutant(
        "set_speeds during a calibration taken",
        "busy",
        "app.py",
        "            if self._calibrating() or self.reboot_at is not None:",
        "            if self.reboot_at is not None:",
    ),
    Mutant(
        "calibrate_imu while a motor runs taken",
        "seq.nack_retry",
        "app.py",
        "            if self.running() or self._calibrating():",
        "            if self._calibrating():",
    ),
    Mutant(
        "ttl_ms 0 stops at once",
        "ttl",
        "app.py",
        "            self.ttl_until = ticks_add(self.now_ms, v[3] or self.default_ttl_ms)",
        "            self.ttl_until = ticks_add(self.now_ms, v[3])",
    ),
    Mutant(
        "the time-to-live 500 ms late",
        "ttl",
        "app.py",
        "        elif self.ttl_until is not None and ticks_diff(now_ms, self.ttl_until) >= 0:",
        "        elif self.ttl_until is not None and ticks_diff(now_ms, self.ttl_until) >= 500:",
    ),
    Mutant(
        "nacks feed the link-loss timer",
        "link_loss.not_fed",
        "app.py",
        "        if ok:\n            self.last_command_ms = self.now_ms",
        "        if True:\n            self.last_command_ms = self.now_ms",
    ),
    Mutant(
        "stale frames feed the link-loss timer",
        "link_loss.not_fed",
        "app.py",
        "        if verdict == DROP:\n            return",
        "        if verdict == DROP:\n            self.last_command_ms = self.now_ms\n"
        "            return",
    ),
    Mutant(
        "link_timeout_ms ignored",
        "link_loss.timeout",
        "app.py",
        "            self.link_timeout_ms = v[5]",
        "            self.link_timeout_ms = self.link_timeout_ms",
    ),
    Mutant(
        "the link-loss stop 40 ms early",
        "link_loss",
        "app.py",
        "_STOP_EARLY_MS = const(6)",
        "_STOP_EARLY_MS = const(40)",
    ),
    Mutant(
        "the link-loss stop says fault 3",
        "link_loss",
        "app.py",
        "            self.fault(schema.FAULT_LINK_LOST, self.link_timeout_ms, keep=True)",
        "            self.fault(schema.FAULT_IMU, self.link_timeout_ms, keep=True)",
    ),
    Mutant(
        "a new session keeps the gait",
        "session",
        "app.py",
        '        set_config\'s changes end with the session that made them."""\n'
        "        self.stop()",
        '        set_config\'s changes end with the session that made them."""',
    ),
    Mutant(
        "a new session keeps the telemetry rate",
        "session",
        "app.py",
        "        self.telemetry_hz = hz\n",
        "",
    ),
    Mutant(
        "the missed fault 1 not told",
        "session.pending",
        "app.py",
        "        if msg_id == _GET_INFO and self.pending:",
        "        if False and self.pending:",
    ),
    Mutant(
        "telemetry_hz 0 means 50",
        "telemetry.rate",
        "app.py",
        "            self.telemetry_hz = v[0]",
        "            self.telemetry_hz = v[0] or 50",
    ),
    Mutant(
        "telemetry truncates motor speeds",
        "telemetry.motors",
        "app.py",
        "    q = (abs(m) * 254 + 32767) // 65534",
        "    q = (abs(m) * 127) // 32767",
    ),
    Mutant(
        "dropped misses CRC errors",
        "telemetry.dropped",
        "app.py",
        "        v[16] = (c[1] + c[2] + c[3] + c[9]) & 0xFF",
        "        v[16] = (c[1] + c[2] + c[9]) & 0xFF",
    ),
    Mutant(
        "another schema hash",
        "session.open",
        "app.py",
        "        h = SCHEMA_HASH\n",
        "        h = SCHEMA_HASH ^ 1\n",
    ),
    # SPEC.md 7: signed commands
    Mutant(
        "the tag never checked",
        "signing.tags",
        "auth.py",
        "        if diff:\n            return BAD_TAG",
        "        if False:\n            return BAD_TAG",
        ("key",),
    ),
    Mutant(
        "the tag's last byte not checked",
        "signing.tags",
        "auth.py",
        "        for i in range(_TAG_LEN):",
        "        for i in range(_TAG_LEN - 1):",
        ("key",),
    ),
    Mutant(
        "the last counter taken again",
        "signing.counters",
        "auth.py",
        "            if _cmp(pkt, at, last, 7 * slot + 1) <= 0:",
        "            if _cmp(pkt, at, last, 7 * slot + 1) < 0:",
        ("key",),
    ),
    Mutant(
        "the floor not checked",
        "reboot.floor",
        "auth.py",
        "        if _cmp(pkt, at, self._floor, 0) <= 0:",
        "        if False:",
        ("key",),
    ),
    Mutant(
        "the floor not written to flash",
        "reboot.floor",
        "auth.py",
        "            self._write_floor(reserved)\n",
        "",
        ("key",),
    ),
    Mutant(
        "2^27 reserved at every boot",
        "reboot.floor",
        "auth.py",
        "        self.step = RESERVE_FIRST",
        "        self.step = RESERVE",
        ("key",),
    ),
    Mutant(
        "a forgotten link leaves the floor",
        "signing.links",
        "auth.py",
        "                if _cmp(last, 7 * slot + 1, self._floor, 0) > 0:",
        "                if False:",
        ("key",),
    ),
    Mutant(
        "identity tells the floor, not the highest counter",
        "signing.floor_told",
        "auth.py",
        "            h = max(h, c)",
        "            h = min(h, c)",
        ("key",),
    ),
    Mutant(
        "fault 8 for every refusal",
        "signing.fault8",
        "auth.py",
        "        if self._fault_ms is None or ticks_diff(now, self._fault_ms) >= 1000:",
        "        if True:",
        ("key",),
    ),
    Mutant(
        "a refused get_info not answered info",
        "signing.unsigned",
        "auth.py",
        "        if c.msg_id == 0x04:  # get_info",
        "        if False:",
        ("key",),
    ),
    Mutant(
        "a refused get_info opens a session",
        "signing.unsigned",
        "auth.py",
        "            board._send_info()\n",
        "            board._send_info()\n            board.new_session()\n",
        ("key",),
    ),
    Mutant(
        "an unsigned stop taken",
        "signing.unsigned",
        "app.py",
        "            if self.auth.check(c.pkt, c.sig_off):",
        "            if c.msg_id != _STOP and self.auth.check(c.pkt, c.sig_off):",
        ("key",),
    ),
    Mutant(
        "refusals feed the link-loss timer",
        "link_loss.not_fed",
        "auth.py",
        "        board._answer(False, c.seq, c.msg_id, 9)  # schema.ERR_AUTH",
        "        board._answer(False, c.seq, c.msg_id, 9)  # schema.ERR_AUTH\n"
        "        board.last_command_ms = board.now_ms",
        ("key",),
    ),
    Mutant(
        "a TCP newcomer takes the link",
        "signing.tcp",
        "links.py",
        "            if self.guarded:\n                if self.cand is not None:",
        "            if False:\n                if self.cand is not None:",
        ("tcp",),
    ),
    # SPEC.md 4 on TCP: each connection its own decoder and numbering; nobody holds a signed
    # board's link without authenticating; who takes the link, with what
    Mutant(
        "one decoder for every connection",
        "tcp.own_decoder",
        "app.py",
        "            codec.use(self.streams[link.src])",
        "            codec.use(self.streams[0])",
        ("tcp",),
    ),
    Mutant(
        "a newcomer's decoder not reset when another connects",
        "tcp.own_decoder",
        "app.py",
        "                if opened & (1 << slot):\n                    self.streams[slot].reset()",
        "                if opened & (1 << slot) and slot == 0:\n"
        "                    self.streams[slot].reset()",
        ("tcp",),
    ),
    Mutant(
        "a newcomer's frames take the holder's numbers",
        "tcp.numbering",
        "app.py",
        "            seq = self.seq1\n            self.seq1 = (seq + 1) & 0xFF",
        "            seq = self.seq\n            self.seq = (seq + 1) & 0xFF",
        ("tcp",),
    ),
    Mutant(
        "a newcomer's numbering not restarted",
        "tcp.numbering",
        "app.py",
        "            if opened & 2:\n                self.seq1 = 0",
        "            if opened & 2:\n                pass",
        ("tcp",),
    ),
    Mutant(
        "a newcomer's info and identity sent to the holder",
        "tcp.numbering",
        "app.py",
        "        self._send(_INFO, self.name, True)",
        "        self._send(_INFO, self.name)",
        ("tcp",),
    ),
    Mutant(
        "a newcomer's nack 9 sent to the holder",
        "tcp.numbering",
        "auth.py",
        "        board._answer(False, c.seq, c.msg_id, 9)  # schema.ERR_AUTH",
        "        board._answer(False, c.seq, c.msg_id, 9, reply=False)",
        ("tcp",),
    ),
    Mutant(
        "faults sent to whoever spoke last",
        "tcp.numbering",
        "app.py",
        "            self.vals[2] = detail\n            self._send(_FAULT)",
        "            self.vals[2] = detail\n            self._send(_FAULT, None, True)",
        ("tcp",),
    ),
    Mutant(
        "the next connection holds a link nobody holds",
        "tcp.no_holder",
        "links.py",
        "            if self.guarded:\n                if self.cand is not None:",
        "            if self.guarded and self.conn is not None:\n"
        "                if self.cand is not None:",
        ("tcp",),
    ),
    Mutant(
        "a refused command from a newcomer takes the link",
        "signing.tcp",
        "app.py",
        "                self.auth.refuse(self, c)  # nack 9, counted, reported; nothing done",
        "                self.auth.refuse(self, c)\n                self.link.src = 1\n"
        "                self.link.authenticated()",
        ("tcp",),
    ),
    Mutant(
        "a reconnecting host keeps the old seq filter",
        "tcp.takeover",
        "app.py",
        "                self.seq1 = 0\n                self.new_session()\n"
        "                self.filter.last = -1",
        "                self.seq1 = 0\n                self.new_session()",
        ("tcp",),
    ),
    Mutant(
        "the old socket not closed on a takeover",
        "tcp.takeover",
        "links.py",
        "        if self.conn is not None:\n            self.conn.close()\n"
        "        self.conn = self.cand",
        "        self.conn = self.cand",
        ("tcp",),
    ),
    Mutant(
        "a takeover opens no session",
        "tcp.takeover",
        "app.py",
        "                self.seq1 = 0\n                self.new_session()",
        "                self.seq1 = 0",
        ("tcp",),
    ),
    Mutant(
        "an unsigned new TCP host's seq filter kept",
        "tcp.new_host",
        "app.py",
        "                self.seq = 0\n                self.new_session()\n"
        "                self.filter.last = -1",
        "                self.seq = 0\n                self.new_session()",
        ("tcp-plain",),
    ),
    Mutant(
        "an unsigned new TCP host's numbering continued",
        "tcp.new_host",
        "app.py",
        "                self.seq = 0\n                self.new_session()",
        "                self.new_session()",
        ("tcp-plain",),
    ),
    Mutant(
        "an unsigned old TCP host's connection kept",
        "tcp.new_host",
        "links.py",
        "            if self.conn is not None:\n                self.conn.close()\n"
        "            self.conn = conn",
        "            self.conn = conn",
        ("tcp-plain",),
    ),
    Mutant(
        "the board's own seq advancing by 2",
        "seq.board",
        "app.py",
        "            seq = self.seq\n            self.seq = (seq + 1) & 0xFF",
        "            seq = self.seq\n            self.seq = (seq + 2) & 0xFF",
    ),
    Mutant(
        "telemetry does not take a seq",
        "seq.board",
        "app.py",
        "            seq = self.seq\n            self.seq = (seq + 1) & 0xFF",
        "            seq = self.seq\n            if msg_id != _TELEMETRY:\n"
        "                self.seq = (seq + 1) & 0xFF",
    ),
    # framing that only a frame with a valid CRC can show
    Mutant(
        "a COBS code past the end taken",
        "framing.cobs",
        "codec.py",
        "        if end > n:\n            return -1",
        "        if end > n:\n            end = n",
    ),
    Mutant(
        "a 600-byte receive buffer",
        "framing.longest",
        "codec.py",
        "_MAX_FRAME = const(280)",
        "_MAX_FRAME = const(600)",
        ("plain", "key"),
    ),
    # counters: what dropped and watchdog count
    Mutant(
        "dropped counts unknown ids",
        "telemetry.dropped",
        "app.py",
        "        v[16] = (c[1] + c[2] + c[3] + c[9]) & 0xFF",
        "        v[16] = (c[1] + c[2] + c[3] + c[9] + c[7]) & 0xFF",
    ),
    Mutant(
        "dropped counts other wire versions",
        "telemetry.dropped",
        "app.py",
        "        v[16] = (c[1] + c[2] + c[3] + c[9]) & 0xFF",
        "        v[16] = (c[1] + c[2] + c[3] + c[9] + c[5]) & 0xFF",
    ),
    Mutant(
        "an idle delimiter counted as short",
        "telemetry.dropped",
        "codec.py",
        "                elif s.rn:\n                    if self._frame(s):",
        "                else:\n                    if not s.rn:\n"
        "                        s.counters[C_SHORT] += 1\n"
        "                    elif self._frame(s):",
    ),
    Mutant(
        "link losses not counted in watchdog",
        "link_loss",
        "app.py",
        "            self.link_losses += 1",
        "            self.link_losses += 0",
    ),
    Mutant(
        "identity tells revision 1",
        "session.open",
        "app.py",
        "        v[0] = schema.PROTOCOL_MINOR",
        "        v[0] = 1",
    ),
    # the reservation after each boot (SPEC.md 7)
    Mutant(
        "the reservation never doubles",
        "reboot.reservation",
        "auth.py",
        "            self.step = min(self.step * 2, RESERVE)",
        "            self.step = min(self.step, RESERVE)",
        ("key",),
    ),
    Mutant(
        "the reservation's doubling not capped",
        "reboot.reservation",
        "auth.py",
        "            self.step = min(self.step * 2, RESERVE)",
        "            self.step = self.step * 2",
        ("key",),
    ),
    Mutant(
        "the reservation starts at 2^27",
        "reboot.reservation",
        "auth.py",
        "        self.step = RESERVE_FIRST  # the next reservation",
        "        self.step = RESERVE  # the next reservation",
        ("key",),
    ),
    # restarts (SPEC.md 4): what the session after one is told
    Mutant(
        "fault 9 missing after a reset",
        "reboot.first_seq",
        "startup.py",
        "    return (_FAULT_RESET, cause & 0xFF)",
        "    return None",
    ),
    Mutant(
        "fault 9 without its cause",
        "reboot.first_seq",
        "startup.py",
        "    return (_FAULT_RESET, cause & 0xFF)",
        "    return (_FAULT_RESET, 0)",
    ),
    Mutant(
        "fault 9's cause in the task's byte",
        "reboot.first_seq",
        "startup.py",
        "    return (_FAULT_RESET, cause & 0xFF)",
        "    return (_FAULT_RESET, (cause & 0xFF) << 8)",
    ),
    Mutant(
        "fault 9 after a power-on",
        "reboot.floor",
        "startup.py",
        "    if cause == machine.PWRON_RESET:\n        return None\n",
        "",
        ("key",),
    ),
]

UNOBSERVABLE = [
    ("the last counter, 2^48 - 1", "taking it would leave the board deaf until it is re-keyed"),
    ("battery low: nack 8, fault 4", "the kit cannot lower a board's battery through the link"),
    ("the kick (kick_ms, kick_threshold)", "a kick drives a motor at full speed; the kit never"),
    ("maintenance", "it resets the board into a mode without the protocol"),
    (
        "fault 2 (a watchdog reset), and a reset told as one",
        "the kit cannot hang a firmware, and an RP2040 tells every reset it did not plan so",
    ),
    ("IMU errors: nack 7, fault 3", "the kit cannot break a board's IMU through the link"),
    ("calibrate_imu's bias", "what the bias is needs the board at rest on a known bench"),
    ("the telemetry cap on a serial link", "USB and TCP carry any rate; a UART at 9600 baud can"),
]
