# Under MicroPython: the MPU-6050 driver against a fake I2C bus serving its registers.
import gc

from fakes import FakeI2C
from mpu6050 import MPU6050


def _bus(ax=0, ay=0, az=16384, gx=0, gy=0, gz=0, chip=0x68):
    bus = FakeI2C()
    regs = {0x75: chip}
    values = (ax, ay, az, 0, gx, gy, gz)
    for k in range(7):
        v = values[k] & 0xFFFF
        regs[0x3B + 2 * k] = v >> 8
        regs[0x3C + 2 * k] = v & 0xFF
    bus.device(0x68, regs)
    return bus


def test_wrong_chip_id_is_a_clear_oserror():
    try:
        MPU6050(_bus(chip=0x70))
    except OSError as e:
        assert "WHO_AM_I 0x70" in str(e)
    else:
        raise AssertionError("accepted a wrong chip")


def test_missing_chip_raises_oserror():
    try:
        MPU6050(FakeI2C())
    except OSError:
        pass
    else:
        raise AssertionError("no device, no error")


def test_configuration_registers():
    bus = _bus()
    MPU6050(bus, accel_range=1, gyro_range=3, rate_hz=200)
    regs = bus.regs[0x68]
    assert regs[0x6B] == 0x01 and regs[0x19] == 4 and regs[0x1C] == 1 << 3
    assert regs[0x1B] == 3 << 3


def test_units():
    imu = MPU6050(
        _bus(ax=8192, ay=-16384, az=16384, gx=1310 // 10 * 10, gz=-655), accel_range=0, gyro_range=0
    )
    imu.read()
    assert imu.accel_mg(0) == 500 and imu.accel_mg(1) == -1000 and imu.accel_mg(2) == 1000
    # 1310 counts at 131 LSB/(deg/s) = 10 deg/s = 174 mrad/s
    assert 173 <= imu.gyro_mrad_s(0) <= 175
    assert -88 <= imu.gyro_mrad_s(2) <= -86


def test_calibration_removes_the_gyro_bias():
    imu = MPU6050(_bus(gx=40, gy=-25, gz=7))
    imu.calibrate(50)
    r = imu.read()
    assert r[4] == 0 and r[5] == 0 and r[6] == 0


def test_read_allocates_nothing():
    imu = MPU6050(_bus(ax=100, gz=5))
    imu.read()
    gc.collect()
    a = gc.mem_alloc()
    for _ in range(100):
        imu.read()
    assert gc.mem_alloc() - a == 0, gc.mem_alloc() - a


def test_a_chip_that_repeats_its_sample_is_stuck():
    from mpu6050 import STUCK

    bus = _bus(gz=5)
    imu = MPU6050(bus)
    bus.dither[0x68] = None  # no noise any more: the chip stopped converting
    for _ in range(STUCK):  # the first of them, then STUCK - 1 repeats
        imu.read()
    try:
        imu.read()
    except OSError as e:
        assert "the same sample again" in str(e), e
    else:
        raise AssertionError("a stuck chip read on")


def test_a_chip_asleep_after_a_brown_out_is_named_and_woken_by_init():
    from mpu6050 import STUCK

    bus = _bus(az=16384)
    imu = MPU6050(bus)
    imu.read()
    regs = bus.regs[0x68]
    for r in range(0x3B, 0x49):  # power lost: asleep (PWR_MGMT_1 0x40), data registers 0
        regs[r] = 0
    regs[0x6B] = 0x40
    bus.dither[0x68] = None
    error = None
    for _ in range(STUCK + 1):
        try:
            imu.read()
        except OSError as e:
            error = e
            break
    assert error is not None and "asleep" in str(error), error
    imu.init()
    assert regs[0x6B] == 0x01 and regs[0x1A] == 0x03 and regs[0x1B] == 2 << 3


def test_a_cancelled_calibration_leaves_the_last_completed_bias():
    bus = _bus(gx=40, gy=-25, gz=7)
    imu = MPU6050(bus)
    imu.calibrate(20)
    assert imu.bias == [40, -25, 7]
    regs = bus.regs[0x68]
    regs[0x47], regs[0x48] = 0x7F, 0x00  # the robot turns: gz 32512 counts
    imu.start_calibration(50)
    for _ in range(10):
        imu.read()
    imu.cancel_calibration()
    for _ in range(100):  # the rest of those samples would have finished it
        imu.read()
    assert not imu.calibrating and imu.bias == [40, -25, 7]
