# MPU-6050 accelerometer and gyroscope over I2C
# (InvenSense, MPU-6000/MPU-6050 Register Map and Descriptions, RM-MPU-6000A).

from micropython import const

_SMPLRT_DIV = const(0x19)
_CONFIG = const(0x1A)
_GYRO_CONFIG = const(0x1B)
_ACCEL_CONFIG = const(0x1C)
_ACCEL_XOUT_H = const(0x3B)
_PWR_MGMT_1 = const(0x6B)
_WHO_AM_I = const(0x75)
_CHIP_ID = const(0x68)

# full-scale codes 0..3: accelerometer 2/4/8/16 g, gyroscope 250/500/1000/2000 deg/s
_ACCEL_LSB_PER_G = (16384, 8192, 4096, 2048)
_GYRO_LSB_PER_DPS_X10 = (1310, 655, 328, 164)
#: repeats of one sample in a row that mean the chip stopped converting
STUCK = const(10)


class MPU6050:
    def __init__(self, i2c, address=0x68, accel_range=2, gyro_range=2, rate_hz=200):
        if not 4 <= rate_hz <= 1000:
            raise ValueError("rate_hz must be in 4..1000")
        self.i2c = i2c
        self.address = address
        self.rate_hz = rate_hz
        self._buf = bytearray(14)
        self._prev = bytearray(14)  # the sample before: a chip that repeats itself is stuck
        self._same = 0  # samples in a row equal to the one before
        self._one = bytearray(1)
        self.bias = [0, 0, 0]  # gyro bias, raw counts (of the last calibration that completed)
        self.raw = [0] * 7  # ax ay az temp gx gy gz, raw counts
        self.accel_range = accel_range
        self.gyro_range = gyro_range
        self._cal_left = 0  # samples still to average for the gyro bias
        self.calibrating = False
        self._cal_n = 0
        self._cal_sum = [0, 0, 0]
        self.init()

    def init(self):
        """Wake the chip and write its configuration: at start, and again after it failed (a
        brown-out leaves an MPU-6050 asleep, its data registers reading 0: register map 4.28)."""
        chip = self._read_reg(_WHO_AM_I)
        if chip != _CHIP_ID:
            raise OSError(
                "MPU-6050 not found at 0x%02x (WHO_AM_I 0x%02x, expected 0x68)"
                % (self.address, chip)
            )
        self._write_reg(_PWR_MGMT_1, 0x01)  # wake, clock from the X gyro PLL
        self._write_reg(_CONFIG, 0x03)  # DLPF 44 Hz: 1 kHz internal rate
        self._write_reg(_SMPLRT_DIV, 1000 // self.rate_hz - 1)
        self.set_ranges(self.accel_range, self.gyro_range)
        self._same = 0

    def _read_reg(self, reg):
        self.i2c.readfrom_mem_into(self.address, reg, self._one)
        return self._one[0]

    def _write_reg(self, reg, value):
        self._one[0] = value
        self.i2c.writeto_mem(self.address, reg, self._one)

    def set_ranges(self, accel_range, gyro_range):
        if not (0 <= accel_range <= 3 and 0 <= gyro_range <= 3):
            raise ValueError("range codes are 0..3")
        self.accel_range = accel_range
        self.gyro_range = gyro_range
        self._accel_lsb = _ACCEL_LSB_PER_G[accel_range]
        # mrad/s per count, Q12: counts / (LSB per deg/s) * pi/180 * 1000, without big ints
        lsb = _GYRO_LSB_PER_DPS_X10[gyro_range]
        self._gyro_q12 = (174533 * 4096 + lsb * 500) // (lsb * 1000)
        self._write_reg(_ACCEL_CONFIG, accel_range << 3)
        self._write_reg(_GYRO_CONFIG, gyro_range << 3)

    def read(self):
        """One sample into self.raw (gyro bias removed); no allocation.

        While a calibration runs, each sample also goes to the bias average; `calibrating`
        turns False when the new bias is in place. Raises OSError for a chip that no longer
        converts: the same 14 bytes read again `STUCK` times in a row (asleep: all zero; the
        sensor noise of a live chip changes some bit of every sample)."""
        b, self._prev = self._prev, self._buf  # read into the older buffer: no copy
        self._buf = b
        self.i2c.readfrom_mem_into(self.address, _ACCEL_XOUT_H, b)
        if b == self._prev:
            self._same += 1
            if self._same >= STUCK:
                self._same = 0
                raise OSError(
                    "MPU-6050 stuck: %s"
                    % ("asleep (reads 0)" if not any(b) else "the same sample again")
                )
        else:
            self._same = 0
        raw = self.raw
        for k in range(7):
            v = (b[2 * k] << 8) | b[2 * k + 1]
            raw[k] = v - 65536 if v & 0x8000 else v
        if self._cal_left:
            s = self._cal_sum
            s[0] += raw[4]
            s[1] += raw[5]
            s[2] += raw[6]
            self._cal_left -= 1
            if not self._cal_left:
                self.calibrating = False
                n = self._cal_n
                self.bias[0] = s[0] // n
                self.bias[1] = s[1] // n
                self.bias[2] = s[2] // n
        raw[4] -= self.bias[0]
        raw[5] -= self.bias[1]
        raw[6] -= self.bias[2]
        return raw

    def accel_mg(self, k):
        """Acceleration on axis k (0-2) in mg."""
        return self.raw[k] * 1000 // self._accel_lsb

    def gyro_mrad_s(self, k):
        """Rotation rate on axis k (0-2) in mrad/s."""
        return (self.raw[4 + k] * self._gyro_q12) >> 12

    def start_calibration(self, samples=200):
        """Average the next `samples` gyro readings (the robot at rest) for the bias, while the
        caller's loop goes on reading; see `calibrating`."""
        if not 1 <= samples <= 2000:
            raise ValueError("samples must be in 1..2000")
        s = self._cal_sum
        s[0] = s[1] = s[2] = 0
        self._cal_n = samples
        self._cal_left = samples
        self.calibrating = True

    def cancel_calibration(self):
        """End a calibration that cannot complete (the chip failed): its samples are thrown
        away and the bias of the last completed calibration (or none) stays."""
        self._cal_left = 0
        self.calibrating = False

    def calibrate(self, samples=200, wait=None):
        """Blocking calibration for bench use: `wait()` is called between samples."""
        self.start_calibration(samples)
        while self._cal_left:
            self.read()
            if wait is not None:
                wait()
