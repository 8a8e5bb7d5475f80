# Stand-ins for machine.PWM and machine.Pin on the unix port (board "virtual"): they keep the
# last value written, so the firmware runs unchanged with no hardware behind it.


class PWM:
    def __init__(self, pin=None, freq=1000, duty_u16=0):
        self._freq = freq
        self._duty = duty_u16

    def freq(self, f=None):
        if f is None:
            return self._freq
        self._freq = f

    def duty_u16(self, d=None):
        if d is None:
            return self._duty
        if not 0 <= d <= 65535:
            raise ValueError("duty out of range")
        self._duty = d


class Pin:
    OUT = 1

    def __init__(self, pin=None, mode=None):
        self._value = 0

    def value(self, v=None):
        if v is None:
            return self._value
        self._value = v
