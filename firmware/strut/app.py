# The board: commands in, motors and telemetry out, and the safety rules of protocol/SPEC.md 4.
#
# Board.poll(now_ms) does one round of the link and the safety checks, so tests drive it with a
# fake clock; run() joins one asyncio task per concern (link, IMU and odometry, telemetry,
# watchdog) on a real board.

from array import array
from time import ticks_add, ticks_diff, ticks_ms

import schema
from codec import C_FLAGS, C_LENGTH, C_RANGE, C_UNKNOWN, C_VERSION, Codec
from micropython import const
from seqfilter import ACT, DROP, SeqFilter
from version import VERSION as FW_VERSION

_SET_SPEEDS = const(0x01)
_STOP = const(0x02)
_HEARTBEAT = const(0x03)
_GET_INFO = const(0x04)
_SET_CONFIG = const(0x05)
_CALIBRATE_IMU = const(0x06)
_RESET_ODOMETRY = const(0x07)
_ACK = const(0x80)
_NACK = const(0x81)
_TELEMETRY = const(0x82)
_INFO = const(0x83)
_FAULT = const(0x84)

_NACK_FOR = {C_VERSION: schema.ERR_VERSION, C_FLAGS: schema.ERR_FLAGS,
             C_UNKNOWN: schema.ERR_UNKNOWN_MSG, C_LENGTH: schema.ERR_BAD_LENGTH,
             C_RANGE: schema.ERR_OUT_OF_RANGE}


class Board:
    def __init__(self, link, motors, imu=None, odometry=None, battery=None, board_id=0,
                 name="strut", link_timeout_ms=250, telemetry_hz=50, low_battery_v=0.0):
        self.link = link  # .readinto(buf) -> n or None; .write(buf, n)
        self.motors = motors
        self.imu = imu
        self.odometry = odometry
        self.battery = battery  # callable -> volts, or None
        self.board_id = board_id
        self.name = name.encode()
        self.codec = Codec(self._on_message, self._on_refused)
        self.filter = SeqFilter()
        self.rx = bytearray(64)
        self.vals = array("i", [0] * 24)
        self.seq = 0
        self.link_timeout_ms = link_timeout_ms
        self.telemetry_hz = telemetry_hz
        self.last_command_ms = None
        self.ttl_until = None
        self.link_losses = 0
        self.now_ms = 0
        self.low_battery_v = low_battery_v
        self.battery_low = False
        self.last_frame_ms = None
        self._interruptible = None
        self._battery_check_ms = None
        motors.stop()  # motors start stopped, whatever state the pins were left in

    # sending
    def _send(self, msg_id, tail=None):
        n = self.codec.encode(msg_id, self.seq, self.vals, tail)
        self.seq = (self.seq + 1) & 0xFF
        self.link.write(self.codec.tx, n)

    def _answer(self, ok, seq, msg_id, error=0):
        self.vals[0] = seq
        self.vals[1] = msg_id
        if ok:
            self._send(_ACK)
        else:
            self.vals[2] = error
            self._send(_NACK)

    def fault(self, code, detail=0):
        self.vals[0] = code
        self.vals[1] = self.now_ms & 0x3FFFFFFF
        self.vals[2] = detail
        self._send(_FAULT)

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
        # get_info opens a host's session: acted on whatever its seq (it actuates nothing), and
        # the commands after it must be newer than it (a host that reconnects starts at seq 0)
        verdict = ACT if msg_id == _GET_INFO else self.filter.check(c.seq)
        if verdict == DROP:
            return
        # any valid command, retries included, proves the link is alive
        self.last_command_ms = self.now_ms
        if verdict == ACT:
            self.filter.acted(c.seq)
            if not self._act(c):
                return
        self._answer(True, c.seq, msg_id)

    def _act(self, c):
        v = c.vals
        msg_id = c.msg_id
        if msg_id == _SET_SPEEDS:
            if self.battery_low:
                self._answer(False, c.seq, msg_id, schema.ERR_FAULTED)
                return False
            self.motors.set((v[0], v[1], v[2]), self.now_ms)
            self.ttl_until = ticks_add(self.now_ms, v[3]) if v[3] else None
        elif msg_id == _STOP:
            self.stop()
        elif msg_id == _GET_INFO:
            self.vals[0] = schema.VERSION
            self.vals[1], self.vals[2], self.vals[3] = FW_VERSION
            self.vals[4] = self.motors.n
            self.codec.big = self.board_id
            self._send(_INFO, self.name)
        elif msg_id == _SET_CONFIG:
            self.telemetry_hz = v[0]
            self.motors.kick_ms = v[1]
            self.motors.kick_threshold = v[2]
            if self.imu is not None:
                self.imu.set_ranges(v[3], v[4])
            self.link_timeout_ms = v[5]
        elif msg_id == _CALIBRATE_IMU:
            if self.imu is None:
                self._answer(False, c.seq, msg_id, schema.ERR_IMU)
                return False
            try:
                self.imu.calibrate(v[0])
            except OSError:
                self._answer(False, c.seq, msg_id, schema.ERR_IMU)
                return False
        elif msg_id == _RESET_ODOMETRY:
            if self.odometry is not None:
                self.odometry.reset()
        return True

    def stop(self):
        self.motors.stop()
        self.ttl_until = None

    def running(self):
        m = self.motors.now
        return m[0] != 0 or m[1] != 0 or m[2] != 0

    def poll(self, now_ms):
        """Read what the link has, then apply the time rules (link loss, time-to-live, kicks)."""
        self.now_ms = now_ms
        while True:
            n = self.link.readinto(self.rx)
            if not n:
                break
            self.codec.feed(self.rx, n)
        if self.running():
            quiet = (self.last_command_ms is None
                     or ticks_diff(now_ms, self.last_command_ms) > self.link_timeout_ms)
            if quiet:
                self.stop()
                self.link_losses += 1
                self.fault(schema.FAULT_LINK_LOST, self.link_timeout_ms)
            elif self.ttl_until is not None and ticks_diff(now_ms, self.ttl_until) >= 0:
                self.stop()
        if self.battery is not None and (self._battery_check_ms is None or ticks_diff(
                now_ms, self._battery_check_ms) >= 1000):
            self._check_battery(now_ms)
        self.motors.update(now_ms)
        set_interrupt = getattr(self.link, "set_interrupt", None)
        if set_interrupt is not None:
            idle = not self.running() and (self.last_frame_ms is None or ticks_diff(
                now_ms, self.last_frame_ms) > 1000)
            if idle != self._interruptible:
                self._interruptible = idle
                set_interrupt(idle)

    def _check_battery(self, now_ms):
        self._battery_check_ms = now_ms
        volts = self.battery()
        if not self.battery_low and volts < self.low_battery_v:
            self.battery_low = True
            self.stop()
            self.fault(schema.FAULT_LOW_BATTERY, int(volts * 1000))
        elif self.battery_low and volts > self.low_battery_v + 0.1:
            self.battery_low = False
        self.last_frame_ms = None
        self._interruptible = None

    def telemetry(self, now_ms):
        """Encode and send one telemetry frame (no allocation once running)."""
        v = self.vals
        v[0] = now_ms & 0x3FFFFFFF
        imu = self.imu
        if imu is not None:
            for k in range(3):
                v[1 + k] = imu.accel_mg(k)
                v[4 + k] = imu.gyro_mrad_s(k)
        else:
            for k in range(1, 7):
                v[k] = 0
        odo = self.odometry
        if odo is not None:
            r, p, _ = odo.filter.euler()
            v[7] = int(r * 10000)
            v[8] = int(p * 10000)
            v[9] = int(odo.yaw() * 10000)
            v[10] = max(-32768, min(32767, int(odo.x * 10000)))
            v[11] = max(-32768, min(32767, int(odo.y * 10000)))
        else:
            v[7] = v[8] = v[9] = v[10] = v[11] = 0
        m = self.motors.now
        v[12] = m[0] * 127 // 32767
        v[13] = m[1] * 127 // 32767
        v[14] = m[2] * 127 // 32767
        v[15] = int(self.battery() * 50) if self.battery is not None else 0
        v[16] = (self.codec.counters[1] + self.codec.counters[3]) & 0xFF
        v[17] = self.link_losses & 0xFF
        self._send(_TELEMETRY)


async def run(board, wdt=None, imu_rate_hz=200):
    """The board's tasks, joined: link and safety, IMU and odometry, telemetry, watchdog."""
    import asyncio

    async def link_task():
        while True:
            board.poll(ticks_ms())
            await asyncio.sleep_ms(2)

    async def imu_task():
        period = 1000 // imu_rate_hz
        dt = period / 1000
        accel = [0.0, 0.0, 0.0]
        gyro = [0.0, 0.0, 0.0]
        while True:
            if board.imu is not None:
                try:
                    board.imu.read()
                except OSError:
                    board.stop()
                    board.fault(schema.FAULT_IMU)
                    await asyncio.sleep_ms(500)
                    continue
                if board.odometry is not None:
                    for k in range(3):
                        accel[k] = board.imu.accel_mg(k) / 1000
                        gyro[k] = board.imu.gyro_mrad_s(k) / 1000
                    board.odometry.update(gyro, accel, dt)
            await asyncio.sleep_ms(period)

    async def telemetry_task():
        while True:
            if board.telemetry_hz:
                board.telemetry(ticks_ms())
                await asyncio.sleep_ms(1000 // board.telemetry_hz)
            else:
                await asyncio.sleep_ms(100)

    async def watchdog_task():
        while True:
            if wdt is not None:
                wdt.feed()
            await asyncio.sleep_ms(100)

    try:
        await asyncio.gather(link_task(), imu_task(), telemetry_task(), watchdog_task())
    finally:
        board.stop()
