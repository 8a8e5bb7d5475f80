# Vibration-motor drivers behind one interface, and the kick-start of the authors' code.
#
# Speeds are integers -32767..32767 (the protocol's raw units: -1 full backward, 0 stopped,
# +1 full forward). PWM objects and pins are passed in, never created here.

from time import ticks_add, ticks_diff

from micropython import const

FULL = const(32767)


class DRV8833:
    """One motor on a DRV8833-style bridge: two PWM inputs (forward: IN1 PWM, IN2 low)."""

    def __init__(self, in1, in2, freq_hz=20000):
        self.in1 = in1
        self.in2 = in2
        in1.freq(freq_hz)
        in2.freq(freq_hz)
        self.set(0)

    def set(self, speed):
        duty = (abs(speed) * 65535) // FULL
        if speed > 0:
            self.in2.duty_u16(0)
            self.in1.duty_u16(duty)
        elif speed < 0:
            self.in1.duty_u16(0)
            self.in2.duty_u16(duty)
        else:
            self.in1.duty_u16(0)
            self.in2.duty_u16(0)


class DRV8876:
    """One motor on a DRV8876-style phase/enable driver: a direction pin and a PWM enable."""

    def __init__(self, phase, enable, freq_hz=20000):
        self.phase = phase
        self.enable = enable
        enable.freq(freq_hz)
        self.set(0)

    def set(self, speed):
        if speed == 0:
            self.enable.duty_u16(0)
            return
        self.phase.value(1 if speed > 0 else 0)
        self.enable.duty_u16((abs(speed) * 65535) // FULL)


class Motors:
    """Three motors with the authors' kick-start (tensegrity-controller.hpp, spinup_motor):
    a motor starting from rest (or reversing) whose |speed| is above kick_threshold / 127 runs
    at full speed in its direction for kick_ms, then at its target. ERM motors do not start
    from rest at low PWM; the authors kicked above 12 of 127 for 200 ms.
    """

    def __init__(self, drivers, kick_ms=200, kick_threshold=12):
        self.drivers = drivers
        self.n = len(drivers)
        self.kick_ms = kick_ms
        self.kick_threshold = kick_threshold  # of 127
        self.target = [0] * self.n
        self.now = [0] * self.n  # what each motor is driven at
        self.kick_until = [0] * self.n
        self.kicking = [False] * self.n
        self.stop()

    def stop(self):
        for i in range(self.n):
            self.target[i] = 0
            self.now[i] = 0
            self.kicking[i] = False
            self.drivers[i].set(0)

    def set(self, speeds, now_ms):
        """New targets (raw ints, speeds[0:n]); kicks the motors that start above the
        threshold."""
        for i in range(self.n):
            s = speeds[i]
            if s < -FULL or s > FULL:
                raise ValueError("speed out of range")
        for i in range(self.n):
            s = speeds[i]
            self.target[i] = s
            above = abs(s) * 127 > self.kick_threshold * FULL
            starting = self.now[i] == 0 or (self.now[i] > 0) != (s > 0)
            if s != 0 and above and starting and self.kick_ms > 0 and abs(s) < FULL:
                self.kicking[i] = True
                self.kick_until[i] = ticks_add(now_ms, self.kick_ms)
                self._drive(i, FULL if s > 0 else -FULL)
            else:
                self.kicking[i] = False
                self._drive(i, s)

    def update(self, now_ms):
        """End kicks whose time is up (call often: every few ms)."""
        for i in range(self.n):
            if self.kicking[i] and ticks_diff(now_ms, self.kick_until[i]) >= 0:
                self.kicking[i] = False
                self._drive(i, self.target[i])

    def _drive(self, i, s):
        self.now[i] = s
        self.drivers[i].set(s)
