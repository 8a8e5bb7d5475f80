# Attitude, yaw and a planar displacement estimate from the IMU, in integers only.
#
# MicroPython boxes every float on the heap: a float filter allocates kilobytes per step. Here
# every quantity is a small integer (below 2**30, the small-int limit of 32-bit boards), so an
# update allocates nothing, and it runs on MCUs without an FPU (the RP2040) at integer speed.
#
# - Gravity: the accelerometer, low-passed (time constant tau_ms), is the up direction.
# - Yaw: the gyro's component about that up direction, integrated with the measured time step;
#   the yaw rule needs only this. Without a magnetometer it drifts with the gyro bias left after
#   calibrate_imu (about 0.1 deg/s for an MPU-6050 calibrated at rest).
# - Roll and pitch: of the gravity direction (CORDIC atan2, 1e-4 rad).
# - Displacement: the acceleration minus gravity, its horizontal part in a frame fixed at the
#   last reset and turned by the yaw (the robot is taken to turn about the vertical only), twice
#   integrated with a leak. Under the motors' vibration it drifts within seconds: it is reported
#   but it is no measure of speed (docs/hardware.md has the figures).

import micropython

# atan(2**-i) in urad, for CORDIC
_ATAN = (785398, 463648, 244979, 124355, 62419, 31240, 15624, 7812, 3906, 1953, 977, 488, 244,
         122, 61, 31)
_PI_URAD = 3141593
_HALF_PI_URAD = 1570796
_TWO_PI_URAD = 6283185
_K_Q24 = 10187709  # the CORDIC gain 0.6072529 in Q24


@micropython.native
def isqrt(n, guess=0):
    """floor(sqrt(n)) for a small integer n >= 0 (Newton; `guess` near the answer is faster)."""
    if n <= 0:
        return 0
    x = guess if guess > 0 else n
    while True:
        y = (x + n // x) >> 1
        if y >= x:
            # Newton from above stops at floor(sqrt(n)); from below, step up to it
            while x * x > n:
                x -= 1
            while (x + 1) * (x + 1) <= n:
                x += 1
            return x
        x = y


@micropython.native
def atan2_e4(y, x):
    """atan2(y, x) in 1e-4 rad, for |x|, |y| < 2**19."""
    if y == 0:
        return 0 if x >= 0 else 31416
    a = 0
    if x < 0:
        if y >= 0:
            x, y = y, -x
            a = _HALF_PI_URAD
        else:
            x, y = -y, x
            a = -_HALF_PI_URAD
    x <<= 10
    y <<= 10
    for i in range(16):
        if y > 0:
            x, y = x + (y >> i), y - (x >> i)
            a += _ATAN[i]
        else:
            x, y = x - (y >> i), y + (x >> i)
            a -= _ATAN[i]
    return (a + 50) // 100


@micropython.native
def cos_sin_q14(angle_urad, out):
    """cos and sin of an angle in urad (any size) into out[0], out[1], Q14."""
    a = angle_urad % _TWO_PI_URAD
    if a > _PI_URAD:
        a -= _TWO_PI_URAD
    flip = 1
    if a > _HALF_PI_URAD:
        a -= _PI_URAD
        flip = -1
    elif a < -_HALF_PI_URAD:
        a += _PI_URAD
        flip = -1
    x = _K_Q24
    y = 0
    for i in range(16):
        if a >= 0:
            x, y = x - (y >> i), y + (x >> i)
            a -= _ATAN[i]
        else:
            x, y = x + (y >> i), y - (x >> i)
            a += _ATAN[i]
    out[0] = flip * ((x + 512) >> 10)
    out[1] = flip * ((y + 512) >> 10)


def _clamp(v, limit):
    return -limit if v < -limit else (limit if v > limit else v)


class Odometry:
    """Feed update() with accelerometer (mg) and gyro (mrad/s) samples and the time step (us)."""

    def __init__(self, tau_ms=300, leak_per_s=0.5):
        self.tau16 = tau_ms * 1000 >> 4  # the low-pass time constant, in 16-us units
        self.leak_mhz = int(leak_per_s * 1000)  # velocity leak, per 1000 s
        self.g16 = [0, 0, 16000]  # low-passed specific force, mg * 16 (starts level)
        self._g_rem = [0, 0, 0]  # the low-pass's remainders, carried: no bias from rounding
        self.gm = [0, 0, 1000]  # the same, mg
        self.gn = 1000  # its norm, mg
        self.h0 = [16384, 0, 0]  # the displacement frame's x axis (body frame, Q14)
        self._cs = [16384, 0]
        self.reset()

    def reset(self):
        """Yaw and displacement to zero (a trial's start): the frame is the body's as it is now."""
        self.yaw_urad = 0
        self._yaw_rem = 0
        self.vx = self.vy = 0  # um/s
        self.x_um = self.y_um = 0
        self._xr = self._yr = 0
        # the horizontal direction of the body axis most perpendicular to up
        g = self.gm
        ax = 0
        if abs(g[1]) < abs(g[ax]):
            ax = 1
        if abs(g[2]) < abs(g[ax]):
            ax = 2
        h = self.h0
        h[0] = h[1] = h[2] = 0
        h[ax] = 16384

    @micropython.native
    def update(self, ax, ay, az, wx, wy, wz, dt_us):
        if dt_us < 1:
            return
        if dt_us > 20000:
            dt_us = 20000  # a late sample: integrate at most 20 ms of it
        # gravity: low-pass of the accelerometer, clamped to +-4 g per axis
        dt16 = dt_us >> 4
        g16 = self.g16
        rem = self._g_rem
        tau16 = self.tau16
        t = ((_clamp(ax, 4000) << 4) - g16[0]) * dt16 + rem[0]
        q = t // tau16
        rem[0] = t - q * tau16
        g16[0] += q
        t = ((_clamp(ay, 4000) << 4) - g16[1]) * dt16 + rem[1]
        q = t // tau16
        rem[1] = t - q * tau16
        g16[1] += q
        t = ((_clamp(az, 4000) << 4) - g16[2]) * dt16 + rem[2]
        q = t // tau16
        rem[2] = t - q * tau16
        g16[2] += q
        gm = self.gm
        gx = (g16[0] + 8) >> 4
        gy = (g16[1] + 8) >> 4
        gz = (g16[2] + 8) >> 4
        gm[0] = gx
        gm[1] = gy
        gm[2] = gz
        gn = isqrt(gx * gx + gy * gy + gz * gz, self.gn)
        if gn < 100:
            return  # free fall or no signal: nothing to measure against
        self.gn = gn
        # yaw: the rotation rate about up, integrated (urad, with the remainder carried)
        rate = (gx * wx + gy * wy + gz * wz) // gn  # mrad/s
        t = rate * dt_us + self._yaw_rem
        q = t // 1000
        self._yaw_rem = t - q * 1000
        y = self.yaw_urad + q
        if y > _PI_URAD:
            y -= _TWO_PI_URAD
        elif y < -_PI_URAD:
            y += _TWO_PI_URAD
        self.yaw_urad = y
        # displacement: horizontal linear acceleration in the reset frame, turned by the yaw
        lx = _clamp(ax - gx, 16000)
        ly = _clamp(ay - gy, 16000)
        lz = _clamp(az - gz, 16000)
        ux = gx * 16384 // gn
        uy = gy * 16384 // gn
        uz = gz * 16384 // gn
        h = self.h0
        d = (h[0] * ux + h[1] * uy + h[2] * uz) >> 14
        hx = h[0] - (d * ux >> 14)
        hy = h[1] - (d * uy >> 14)
        hz = h[2] - (d * uz >> 14)
        hn = isqrt(hx * hx + hy * hy + hz * hz, 16384)
        if hn < 1000:
            return  # the frame's axis points up now: the robot turned over
        kx = (uy * hz - uz * hy) >> 14
        ky = (uz * hx - ux * hz) >> 14
        kz = (ux * hy - uy * hx) >> 14
        p = _clamp((lx * hx + ly * hy + lz * hz) // hn, 16000)  # mg along the frame's x
        r = _clamp((lx * kx + ly * ky + lz * kz) // hn, 16000)  # and its y
        cs = self._cs
        cos_sin_q14(y, cs)
        awx = (p * cs[0] - r * cs[1]) >> 14
        awy = (p * cs[1] + r * cs[0]) >> 14
        # velocity (um/s): 1 mg for 1 us is 1/101.97 um/s; a leak keeps the drift bounded
        vx = self.vx + awx * dt_us // 102
        vy = self.vy + awy * dt_us // 102
        vx -= ((vx // 1000) * dt_us // 1000) * self.leak_mhz // 1000
        vy -= ((vy // 1000) * dt_us // 1000) * self.leak_mhz // 1000
        vx = _clamp(vx, 1000000)
        vy = _clamp(vy, 1000000)
        self.vx = vx
        self.vy = vy
        t = (vx >> 6) * dt_us + self._xr
        q = t // 15625
        self._xr = t - q * 15625
        self.x_um = _clamp(self.x_um + q, 300000000)
        t = (vy >> 6) * dt_us + self._yr
        q = t // 15625
        self._yr = t - q * 15625
        self.y_um = _clamp(self.y_um + q, 300000000)

    def yaw_e4(self):
        """Yaw since the last reset, 1e-4 rad, in [-pi, pi]."""
        return self.yaw_urad // 100

    def roll_e4(self):
        return atan2_e4(self.gm[1], self.gm[2])

    def pitch_e4(self):
        g = self.gm
        return atan2_e4(-g[0], isqrt(g[1] * g[1] + g[2] * g[2], self.gn))
