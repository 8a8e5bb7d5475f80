# Under MicroPython: the attitude filter and the odometry.
import math

from odometry import Mahony, Odometry


def test_at_rest_level_stays_level():
    f = Mahony()
    for _ in range(200):
        f.update(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.005)
    r, p, y = f.euler()
    assert abs(r) < 1e-6 and abs(p) < 1e-6 and abs(y) < 1e-6


def test_tilt_converges_to_the_accelerometer():
    f = Mahony(kp=2.0)
    # 30 degrees of roll: gravity seen in the body frame
    a = math.radians(30)
    for _ in range(2000):
        f.update(0.0, 0.0, 0.0, 0.0, math.sin(a), math.cos(a), 0.005)
    assert abs(f.euler()[0] - a) < 0.01


def test_yaw_integrates_the_gyro_and_resets():
    o = Odometry()
    for _ in range(200):  # 1 s at 0.5 rad/s
        o.update((0.0, 0.0, 0.5), (0.0, 0.0, 1.0), 0.005)
    assert abs(o.yaw() - 0.5) < 0.01
    o.reset()
    assert abs(o.yaw()) < 1e-9 and o.x == 0.0 and o.y == 0.0


def test_yaw_wraps():
    o = Odometry()
    for _ in range(800):  # 4 s at 1 rad/s = 4 rad
        o.update((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), 0.005)
    assert abs(o.yaw() - (4 - 2 * math.pi)) < 0.02


def test_displacement_follows_a_push_then_leaks():
    o = Odometry(leak_per_s=0.5)
    for _ in range(100):  # 0.5 s at 0.1 g forward
        o.update((0.0, 0.0, 0.0), (0.1, 0.0, 1.0), 0.005)
    assert o.x > 0.05 and abs(o.y) < 1e-6
    x = o.x
    for _ in range(400):
        o.update((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.005)
    v_end = o.vx
    assert o.x > x and v_end < 0.2 * 0.49  # the velocity estimate decays at rest
