# The board: commands in, motors and telemetry out, and the safety rules of protocol/SPEC.md 4.
#
# Board.poll(now_ms) does one round of the link and the safety checks, so tests drive it with a
# fake clock; tasks.run() joins one supervised asyncio task per concern (link, IMU and
# odometry, telemetry, watchdog) on a real board. Nothing allocates per frame or per IMU step.

from array import array
from time import ticks_add, ticks_diff

import schema
from codec import C_FLAGS, C_LENGTH, C_RANGE, C_UNKNOWN, C_VERSION, SCHEMA_HASH, Codec, Stream
from micropython import const
from seqfilter import ACT, DROP, REACK, SeqFilter
from version import VERSION as FW_VERSION

_SET_SPEEDS = const(0x01)
_STOP = const(0x02)
_HEARTBEAT = const(0x03)
_GET_INFO = const(0x04)
_SET_CONFIG = const(0x05)
_CALIBRATE_IMU = const(0x06)
_RESET_ODOMETRY = const(0x07)
_MAINTENANCE = const(0x08)
_ACK = const(0x80)
_NACK = const(0x81)
_TELEMETRY = const(0x82)
_INFO = const(0x83)
_FAULT = const(0x84)
_LOG = const(0x85)
_IDENTITY = const(0x86)
_TELEMETRY_FRAME = const(43)  # bytes on the wire: 32 payload + 11 (SPEC.md 2)
# at most this many reads of rx (64 bytes each) per poll: 64 KB/s at a 2-ms poll, more than
# any of the links carries, and a bounded time before telemetry and the watchdog run again
_READS_PER_POLL = const(2)
# the link-loss stop fires this much before link_timeout_ms, so that with the poll period and
# the other tasks' turns it is never later than link_timeout_ms (SPEC.md 4)
_STOP_EARLY_MS = const(6)

_NACK_FOR = {
    C_VERSION: schema.ERR_VERSION,
    C_FLAGS: schema.ERR_FLAGS,
    C_UNKNOWN: schema.ERR_UNKNOWN_MSG,
    C_LENGTH: schema.ERR_BAD_LENGTH,
    C_RANGE: schema.ERR_OUT_OF_RANGE,
}


def _to_127(m):
    """A motor's speed, raw -32767..32767, at telemetry's scale 1/127: round(m / 32767 * 127)
    with halves away from zero (SPEC.md 5), exactly, in small integers."""
    q = (abs(m) * 254 + 32767) // 65534
    return -q if m < 0 else q


def _round_up_half(x):
    """round(x) for x >= 0 with halves up, exactly (C's lround, SPEC.md 5): x + 0.5 would
    round the sum first (0.49999999999999994 + 0.5 is 1.0 in doubles, where lround gives 0)."""
    r = int(x)
    return r + 1 if x - r >= 0.5 else r


#: the supervised tasks, as fault FAULT_TASK numbers them in its detail
TASKS = ("link", "imu", "telemetry", "watchdog")


class Board:
    def __init__(
        self,
        link,
        motors,
        imu=None,
        odometry=None,
        battery=None,
        board_id=0,
        name="strut",
        link_timeout_ms=250,
        telemetry_hz=50,
        low_battery_v=0.0,
        default_ttl_ms=10000,
        boot_fault=0,
        reboot=None,
        auth=None,
    ):
        # links.Link: .readinto(buf) -> n or None and .src; .write(buf, n), .reply(buf, n);
        # .opened(), .held(), .authenticated(); .slots connections at most
        self.link = link
        self.motors = motors
        self.imu = imu
        self.odometry = odometry
        self.battery = battery  # callable -> volts, or None
        self.board_id = board_id
        self.name = name.encode()
        self.codec = Codec(self._on_message, self._on_refused)
        # each connection its own decoder state and counters, and its own numbering of the
        # frames the board sends it (SPEC.md 4): slot 0 the holder, slot 1 a TCP newcomer
        self.streams = [self.codec.stream]
        if link.slots > 1:
            self.streams.append(Stream())
        self.filter = SeqFilter()
        self.rx = bytearray(64)
        self.vals = array("i", [0] * 24)
        self.seq = 0  # the holder's numbering
        self.seq1 = 0  # a newcomer's
        self.now_ms = 0
        self.boot_ms = None  # the clock at the first poll: board_ms counts from there
        self.default_ttl_ms = default_ttl_ms
        self.low_battery_v = low_battery_v
        self.battery_low = False
        self.battery_v = 0.0
        self._battery_raw = 0  # in telemetry units (0.02 V): no float per frame
        # what set_config may change; each new session starts from these again
        self._session_defaults = (
            telemetry_hz,
            motors.kick_ms,
            motors.kick_threshold,
            link_timeout_ms,
        )
        self.telemetry_hz = telemetry_hz
        self.link_timeout_ms = link_timeout_ms
        self.last_command_ms = None
        self.ttl_until = None
        self.link_losses = 0
        self.last_frame_ms = None
        self._interruptible = None
        self._battery_check_ms = None
        # faults the host may have missed (a reset cause, a link loss), told to the next session
        self.pending = [(boot_fault[0], 0, boot_fault[1])] if boot_fault else []
        self.calib_seq = -1  # seq of the calibrate_imu being carried out, answered when done
        self.reboot = reboot  # callable: into maintenance mode (main.py gives it)
        self.reboot_at = None
        self._imu_down = False
        self._imu_fresh = False  # a sample was read since the IMU (or its task) last failed
        self.gave_up = None  # the task run() gave up on, if it did
        self.auth = auth  # auth.Auth with the board's key, or None: unsigned commands (1.0)
        self.broken = None  # why the firmware could not start (startup.cannot_start), or None
        # on a board with a key, a link's new connection takes no session until a command
        # from it is authenticated (link.authenticated(): TCP; the other links have one host)
        if auth is not None:
            link.guarded = True
        # the answer given to the command last acted on (0: ack, else the nack's error), so
        # that a retry of it gets the same answer (SPEC.md 4)
        self.answer_id = 0
        self.answer_error = 0
        # telemetry takes at most 3/4 of what a serial link carries (SPEC.md 4); 0: unknown
        bps = getattr(link, "bytes_per_s", 0)
        self.telemetry_min_ms = (_TELEMETRY_FRAME * 4000 + 3 * bps - 1) // (3 * bps) if bps else 2
        motors.stop()  # motors start stopped, whatever state the pins were left in
        link.write(b"\x00", 1)  # closes whatever boot text the host's decoder holds

    # sending
    def _send(self, msg_id, tail=None, reply=False):
        """To the holder, or (reply) back where the command being handled came from (TCP: a
        newcomer's answers to it), numbered in that connection's own seq."""
        to = self.link.src if reply else 0
        if to:
            seq = self.seq1
            self.seq1 = (seq + 1) & 0xFF
        else:
            seq = self.seq
            self.seq = (seq + 1) & 0xFF
        n = self.codec.encode(msg_id, seq, self.vals, tail, clamp=msg_id == _TELEMETRY)
        if to:
            self.link.reply(self.codec.tx, n)
        else:
            self.link.write(self.codec.tx, n)

    def _answer(self, ok, seq, msg_id, error=0, record=False, reply=True):
        if record:  # the answer to the command last acted on: a retry of it gets it again
            self.answer_id = msg_id
            self.answer_error = 0 if ok else error
        if ok:
            self.last_command_ms = self.now_ms  # only acked commands keep the motors alive
        self.vals[0] = seq
        self.vals[1] = msg_id
        if ok:
            self._send(_ACK, None, reply)
        else:
            self.vals[2] = error
            self._send(_NACK, None, reply)

    def fault(self, code, detail=0, keep=False):
        """A fault, to the host that holds the link. One no host hears (nobody holds it), one
        while no host has had a command acked for a second (on USB or a radio nobody may be
        listening: an IMU lost overnight), or one the host may miss (keep: a link loss),
        waits for the next session too (SPEC.md 4)."""
        at = self.uptime_ms(self.now_ms)
        detail &= 0xFFFF
        held = self.link.held()
        if held:
            self.vals[0] = code
            self.vals[1] = at
            self.vals[2] = detail
            self._send(_FAULT)
        quiet = self.last_command_ms is None or ticks_diff(self.now_ms, self.last_command_ms) > 1000
        if keep or quiet or not held:
            self._keep(code, at, detail)

    def _keep(self, code, at_ms, detail):
        """A fault for the next session: the latest of each code, four codes at most."""
        pending = self.pending
        for k in range(len(pending)):
            if pending[k][0] == code:
                pending[k] = (code, at_ms, detail)
                return
        if len(pending) < 4:
            pending.append((code, at_ms, detail))

    def log(self, level, text, reply=False):
        """A log frame (error paths only: the text is built by the caller); with reply, to
        the connection whose command is being handled."""
        data = text.encode()
        if len(data) > 200:
            data = data[:200]
            while data and (data[-1] & 0xC0) == 0x80:  # do not cut a UTF-8 sequence
                data = data[:-1]
            if data and data[-1] >= 0xC0:
                data = data[:-1]
        self.vals[0] = level
        self._send(_LOG, data, reply)

    # receiving
    def _on_refused(self, codec, counter):
        self.last_frame_ms = self.now_ms
        error = _NACK_FOR.get(counter)
        if error is not None:
            self._answer(False, codec.seq, codec.msg_id, error)

    def _on_message(self, c):
        self.last_frame_ms = self.now_ms
        msg_id = c.msg_id
        if msg_id >= 0x80:  # board-to-host messages are not commands
            self._answer(False, c.seq, msg_id, schema.ERR_UNKNOWN_MSG)
            return
        if self.broken is not None:  # it cannot start: nothing is acted on, and it says why
            if msg_id == _GET_INFO:
                self._send_info()
                self.log(4, self.broken, reply=True)
            self._answer(False, c.seq, msg_id, schema.ERR_FAULTED)
            return
        if self.auth is not None:
            if self.auth.check(c.pkt, c.sig_off):
                self.auth.refuse(self, c)  # nack 9, counted, reported; nothing done
                return
            if self.link.authenticated():
                # a TCP newcomer's first authenticated command: it holds the link now, with
                # its own decoder and numbering, and a session of its own
                s = self.streams
                held = s[0]
                s[0] = s[1]
                s[1] = held
                held.reset()
                self.seq = self.seq1
                self.seq1 = 0
                self.new_session()
                self.filter.last = -1
        # get_info opens a host's session: acted on whatever its seq (it actuates nothing), and
        # the commands after it must be newer than it (a host that reconnects starts at seq 0)
        verdict = ACT if msg_id == _GET_INFO else self.filter.check(c.seq)
        if verdict == DROP:
            return
        if verdict == REACK:
            if self.calib_seq == c.seq:
                return  # still calibrating: the answer comes when it is done
            # the same answer again, ack or nack: a retry is not a second command
            err = self.answer_error
            self._answer(err == 0, c.seq, self.answer_id, err)
            return
        self.filter.acted(c.seq)
        self.answer_id = msg_id
        if not self._act(c):
            return
        self._answer(True, c.seq, msg_id, record=True)
        if msg_id == _GET_INFO and self.pending:
            for code, at_ms, detail in self.pending:
                self.vals[0] = code
                self.vals[1] = at_ms
                self.vals[2] = detail
                self._send(_FAULT, None, True)
            self.pending = []

    def _calibrating(self):
        return self.calib_seq >= 0

    def _act(self, c):
        v = c.vals
        msg_id = c.msg_id
        if msg_id == _SET_SPEEDS:
            if self.battery_low:
                self._answer(False, c.seq, msg_id, schema.ERR_FAULTED, True)
                return False
            if self._calibrating() or self.reboot_at is not None:
                self._answer(False, c.seq, msg_id, schema.ERR_BUSY, True)
                return False
            self.motors.set(v, self.now_ms)  # m1..m3 are v[0:3]: no tuple made
            self.ttl_until = ticks_add(self.now_ms, v[3] or self.default_ttl_ms)
        elif msg_id == _STOP:
            self.stop()
        elif msg_id == _GET_INFO:
            self.new_session()
            self._send_info()
        elif msg_id == _SET_CONFIG:
            if self.imu is not None:
                self.imu.set_ranges(v[3], v[4])
            self.telemetry_hz = v[0]
            self.motors.kick_ms = v[1]
            self.motors.kick_threshold = v[2]
            self.link_timeout_ms = v[5]
        elif msg_id == _CALIBRATE_IMU:
            if self.imu is None:
                self._answer(False, c.seq, msg_id, schema.ERR_IMU, True)
                return False
            if self.running() or self._calibrating():
                self._answer(False, c.seq, msg_id, schema.ERR_BUSY, True)
                return False
            self.imu.start_calibration(v[0])
            self.calib_seq = c.seq
            return False  # answered by calibration_done()
        elif msg_id == _RESET_ODOMETRY:
            if self.odometry is not None:
                self.odometry.reset()
        elif msg_id == _MAINTENANCE:
            if self.reboot is None:
                self._answer(False, c.seq, msg_id, schema.ERR_UNKNOWN_MSG, True)
                return False
            self.stop()
            self.reboot_at = ticks_add(self.now_ms, 100)  # after the ack is on its way
        return True

    def _send_info(self):
        """info, then identity (SPEC.md 5): who the board is, which table and mode it speaks."""
        v = self.vals
        v[0] = schema.VERSION
        v[1], v[2], v[3] = FW_VERSION
        v[4] = self.motors.n
        self.codec.big = self.board_id
        self._send(_INFO, self.name, True)
        v[0] = schema.PROTOCOL_MINOR
        h = SCHEMA_HASH
        v[1] = h - 0x100000000 if h >= 0x80000000 else h  # the int32 array holds it signed
        auth = self.auth
        v[2] = 0 if auth is None else 1
        v[3] = 0 if auth is None else auth.refused
        self.codec.big = 0 if auth is None else auth.highest()
        self._send(_IDENTITY, None, True)

    def telemetry_period_ms(self):
        """The telemetry period: 1/telemetry_hz, or longer where the link cannot carry it."""
        return max(1000 // self.telemetry_hz, self.telemetry_min_ms)

    def calibration_done(self, ok, why=None):
        """The IMU task finished (ok) or failed the calibration: answer its command. A failed
        calibration is cancelled: none of its samples reach the bias, which stays that of the
        last calibration that completed (none: no bias), and a log line says so."""
        seq, self.calib_seq = self.calib_seq, -1
        if not ok and self.imu is not None:
            self.imu.cancel_calibration()
        if seq >= 0:
            # to the holder, whose command it was: not to whoever sent the bytes read last
            self._answer(
                ok,
                seq,
                _CALIBRATE_IMU,
                0 if ok else schema.ERR_IMU,
                record=seq == self.filter.last,
                reply=False,
            )
            if not ok:
                self.log(3, "IMU calibration failed (%s): the gyro bias is unchanged" % why)

    def new_session(self):
        """Another host (or this one again) took the link: its gait is not ours to keep, and
        set_config's changes end with the session that made them."""
        self.stop()
        hz, kick_ms, kick_threshold, timeout = self._session_defaults
        self.telemetry_hz = hz
        self.motors.kick_ms = kick_ms
        self.motors.kick_threshold = kick_threshold
        self.link_timeout_ms = timeout

    def stop(self):
        self.motors.stop()
        self.ttl_until = None

    def running(self):
        m = self.motors.now
        return m[0] != 0 or m[1] != 0 or m[2] != 0

    def uptime_ms(self, now_ms):
        """board_ms (SPEC.md 5): since the firmware started, wrapping at 2^30 as ticks do; a
        board that restarted counts from 0 again (a host sees a reboot in it)."""
        if self.boot_ms is None:
            self.boot_ms = now_ms
        return ticks_diff(now_ms, self.boot_ms) & 0x3FFFFFFF

    def poll(self, now_ms):
        """Read what the link has, then apply the time rules (link loss, time-to-live, kicks)."""
        self.now_ms = now_ms
        if self.boot_ms is None:
            self.boot_ms = now_ms
        link = self.link
        opened = link.opened()
        if opened:
            # a new connection: its bytes, counters and numbering start afresh (SPEC.md 4)
            for slot in range(2):
                if opened & (1 << slot):
                    self.streams[slot].reset()
            if opened & 1:  # a new TCP host on a board without a key: a session is its
                self.seq = 0
                self.new_session()
                self.filter.last = -1
            if opened & 2:
                self.seq1 = 0
        codec = self.codec
        for _ in range(_READS_PER_POLL):  # bounded: a flood of frames must not starve the rest
            n = link.readinto(self.rx)
            if not n:
                break
            codec.use(self.streams[link.src])
            codec.feed(self.rx, n)
        self.check_deadline(now_ms)
        if self.battery is not None and (
            self._battery_check_ms is None or ticks_diff(now_ms, self._battery_check_ms) >= 1000
        ):
            self._check_battery(now_ms)
        self.motors.update(now_ms)
        set_interrupt = getattr(self.link, "set_interrupt", None)
        if set_interrupt is not None:
            idle = not self.running() and (
                self.last_frame_ms is None or ticks_diff(now_ms, self.last_frame_ms) > 1000
            )
            if idle != self._interruptible:
                self._interruptible = idle
                set_interrupt(idle)
        if self.reboot_at is not None and ticks_diff(now_ms, self.reboot_at) >= 0:
            self.stop()
            self.reboot()

    def check_deadline(self, now_ms):
        """The link-loss stop and the time-to-live: every poll, and after each step of another
        task (an IMU transfer, a telemetry frame), so that no task delays the stop by more than
        its own step, bounded (an I2C transfer by its timeout, startup.py)."""
        if not self.running():
            return
        if ticks_diff(now_ms, self.now_ms) > 0:
            self.now_ms = now_ms
        # stopped by link_timeout_ms after the last acked command arrived, at the latest: the
        # check runs every few milliseconds, so it fires up to _STOP_EARLY_MS before that
        quiet = (
            self.last_command_ms is None
            or ticks_diff(now_ms, self.last_command_ms) >= self.link_timeout_ms - _STOP_EARLY_MS
        )
        if quiet:
            self.stop()
            self.link_losses += 1
            # the host is likely gone: the next session is told too
            self.fault(schema.FAULT_LINK_LOST, self.link_timeout_ms, keep=True)
        elif self.ttl_until is not None and ticks_diff(now_ms, self.ttl_until) >= 0:
            self.stop()

    def _check_battery(self, now_ms):
        self._battery_check_ms = now_ms
        volts = self.battery()
        self.battery_v = volts
        # telemetry units of 1/50 V, rounded as SPEC.md 5 says (x * N, halves away from zero)
        self._battery_raw = _round_up_half(volts * 50) if volts > 0 else 0
        if not self.battery_low and volts < self.low_battery_v:
            self.battery_low = True
            self.stop()
            self.fault(schema.FAULT_LOW_BATTERY, int(volts * 1000))
        elif self.battery_low and volts > self.low_battery_v + 0.1:
            self.battery_low = False

    def telemetry(self, now_ms):
        """Encode and send one telemetry frame (no allocation; values beyond a field's range
        are clamped to it, never refused); none while no host holds the link."""
        if not self.link.held():
            return
        v = self.vals
        v[0] = self.uptime_ms(now_ms)
        imu = self.imu
        if imu is not None and self._imu_fresh:
            for k in range(3):
                v[1 + k] = imu.accel_mg(k)
                v[4 + k] = imu.gyro_mrad_s(k)
        else:  # no sample to give: never the last one again, which a host would take as news
            for k in range(1, 7):
                v[k] = schema.NO_READING
        odo = self.odometry
        if odo is not None:
            v[7] = odo.roll_e4()
            v[8] = odo.pitch_e4()
            v[9] = odo.yaw_e4()
            v[10] = odo.x_um // 100
            v[11] = odo.y_um // 100
        else:
            v[7] = v[8] = v[9] = v[10] = v[11] = 0
        m = self.motors.now
        v[12] = _to_127(m[0])
        v[13] = _to_127(m[1])
        v[14] = _to_127(m[2])
        v[15] = self._battery_raw
        # frames the holder's connection had dropped unanswered (SPEC.md 5): framing, short,
        # crc and oversize
        c = self.streams[0].counters
        v[16] = (c[1] + c[2] + c[3] + c[9]) & 0xFF
        v[17] = self.link_losses & 0xFF
        self._send(_TELEMETRY)

    def imu_step(self, dt_us):
        """One IMU sample into the odometry (and the calibration, while one runs)."""
        imu = self.imu
        was = imu.calibrating
        imu.read()
        self._imu_fresh = True
        if was and not imu.calibrating:
            self.calibration_done(True)
        odo = self.odometry
        if odo is not None:
            odo.update(
                imu.accel_mg(0),
                imu.accel_mg(1),
                imu.accel_mg(2),
                imu.gyro_mrad_s(0),
                imu.gyro_mrad_s(1),
                imu.gyro_mrad_s(2),
                dt_us,
            )

    def imu_failed(self, error):
        """The IMU stopped answering or converting: motors off, a calibration under way fails,
        the host told (fault 3, then a log line); imu_recover() brings it back."""
        self.stop()
        if self._calibrating():
            self.calibration_done(False, "IMU error")
        self._imu_fresh = False
        self._imu_down = True
        self.fault(schema.FAULT_IMU)
        self.log(3, "IMU: %s" % (error,))

    def imu_recover(self):
        """Initialise the IMU again (wake it, write its configuration): True once it answers."""
        try:
            self.imu.init()
        except OSError:
            return False
        if self._imu_down:
            self._imu_down = False
            self.log(1, "IMU: initialised again")
        return True

    def task_failed(self, index, error):
        """A task raised: motors off, the host told (fault, then a log line with the error)."""
        self.stop()
        if index == 1:
            self._imu_fresh = False
        try:
            if self._calibrating():
                self.calibration_done(False, "%s task failed" % TASKS[index])
            self.fault(schema.FAULT_TASK, index)
            self.log(3, "%s task: %s: %s" % (TASKS[index], type(error).__name__, error))
        except Exception:  # the link itself may be what failed: the motors are off anyway
            pass
