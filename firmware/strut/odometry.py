# Attitude (Mahony complementary filter), yaw, and a planar displacement estimate.
#
# Limits, honestly: without a magnetometer the yaw drifts with the gyro bias (about 1 deg/min
# after calibration at rest); the displacement is a double integral of acceleration and drifts
# quadratically, made worse by the motors' vibration (several g at 70-80 Hz). It is reset at each
# trial start and is good for a few seconds at best; use motion capture to measure speed.

import math

G = 9.80665


class Mahony:
    """Quaternion attitude from gyro (rad/s) and accelerometer (any unit) samples."""

    def __init__(self, kp=1.0, ki=0.0):
        self.kp = kp
        self.ki = ki
        self.q0, self.q1, self.q2, self.q3 = 1.0, 0.0, 0.0, 0.0
        self.ix = self.iy = self.iz = 0.0

    def reset(self):
        self.q0, self.q1, self.q2, self.q3 = 1.0, 0.0, 0.0, 0.0
        self.ix = self.iy = self.iz = 0.0

    def update(self, gx, gy, gz, ax, ay, az, dt):
        q0, q1, q2, q3 = self.q0, self.q1, self.q2, self.q3
        n = math.sqrt(ax * ax + ay * ay + az * az)
        if n > 0.0:
            ax, ay, az = ax / n, ay / n, az / n
            # gravity direction the attitude predicts, and its error against the measured one
            vx = 2.0 * (q1 * q3 - q0 * q2)
            vy = 2.0 * (q0 * q1 + q2 * q3)
            vz = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
            ex = ay * vz - az * vy
            ey = az * vx - ax * vz
            ez = ax * vy - ay * vx
            if self.ki > 0.0:
                self.ix += self.ki * ex * dt
                self.iy += self.ki * ey * dt
                self.iz += self.ki * ez * dt
            gx += self.kp * ex + self.ix
            gy += self.kp * ey + self.iy
            gz += self.kp * ez + self.iz
        h = 0.5 * dt
        q0, q1, q2, q3 = (q0 + (-q1 * gx - q2 * gy - q3 * gz) * h,
                          q1 + (q0 * gx + q2 * gz - q3 * gy) * h,
                          q2 + (q0 * gy - q1 * gz + q3 * gx) * h,
                          q3 + (q0 * gz + q1 * gy - q2 * gx) * h)
        n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        self.q0, self.q1, self.q2, self.q3 = q0 / n, q1 / n, q2 / n, q3 / n

    def euler(self):
        """(roll, pitch, yaw) in rad."""
        q0, q1, q2, q3 = self.q0, self.q1, self.q2, self.q3
        roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
        s = 2.0 * (q0 * q2 - q3 * q1)
        pitch = math.asin(max(-1.0, min(1.0, s)))
        yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
        return roll, pitch, yaw

    def to_world(self, x, y, z):
        """Rotate a body-frame vector into the world frame."""
        q0, q1, q2, q3 = self.q0, self.q1, self.q2, self.q3
        return ((1 - 2 * (q2 * q2 + q3 * q3)) * x + 2 * (q1 * q2 - q0 * q3) * y
                + 2 * (q1 * q3 + q0 * q2) * z,
                2 * (q1 * q2 + q0 * q3) * x + (1 - 2 * (q1 * q1 + q3 * q3)) * y
                + 2 * (q2 * q3 - q0 * q1) * z,
                2 * (q1 * q3 - q0 * q2) * x + 2 * (q2 * q3 + q0 * q1) * y
                + (1 - 2 * (q1 * q1 + q2 * q2)) * z)


class Odometry:
    """Attitude, yaw relative to the last reset, and a leaky double integral of acceleration."""

    def __init__(self, kp=1.0, leak_per_s=0.5):
        self.filter = Mahony(kp)
        self.leak_per_s = leak_per_s
        self.reset()

    def reset(self):
        self.x = self.y = 0.0
        self.vx = self.vy = 0.0
        self.yaw0 = self.filter.euler()[2]

    def update(self, gyro, accel_g, dt):
        """gyro (rad/s, 3), accel_g (g, 3), dt (s)."""
        f = self.filter
        f.update(gyro[0], gyro[1], gyro[2], accel_g[0], accel_g[1], accel_g[2], dt)
        wx, wy, _ = f.to_world(accel_g[0] * G, accel_g[1] * G, accel_g[2] * G)
        k = 1.0 - self.leak_per_s * dt
        self.vx = (self.vx + wx * dt) * k
        self.vy = (self.vy + wy * dt) * k
        self.x += self.vx * dt
        self.y += self.vy * dt

    def yaw(self):
        """Yaw since the last reset, wrapped to [-pi, pi]."""
        d = self.filter.euler()[2] - self.yaw0
        while d > math.pi:
            d -= 2 * math.pi
        while d < -math.pi:
            d += 2 * math.pi
        return d
