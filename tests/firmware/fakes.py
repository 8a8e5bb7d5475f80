# Fake hardware for the firmware's tests under MicroPython: I2C with registers, PWM, pins, clock.


class FakeI2C:
    """Serves a register file per address; readfrom_mem_into reads consecutive registers.

    A sensor's noise changes its samples from one reading to the next: the lowest bit of the
    register `dither` gives (the MPU-6050's TEMP_OUT_L, 0x42, unless told otherwise) flips
    after every read that includes it. dither=None: a chip that repeats itself (stuck)."""

    def __init__(self):
        self.regs = {}
        self.writes = []
        self.dither = {}

    def device(self, address, regs, dither=0x42):
        self.regs[address] = regs
        self.dither[address] = dither

    def readfrom_mem_into(self, address, reg, buf):
        if address not in self.regs:
            raise OSError(19)  # ENODEV, as machine.I2C raises for no ACK
        r = self.regs[address]
        for i in range(len(buf)):
            buf[i] = r.get(reg + i, 0)
        d = self.dither.get(address)
        if d is not None and reg <= d < reg + len(buf):
            r[d] = r.get(d, 0) ^ 1

    def writeto_mem(self, address, reg, buf):
        if address not in self.regs:
            raise OSError(19)
        for i in range(len(buf)):
            self.regs[address][reg + i] = buf[i]
        self.writes.append((reg, bytes(buf)))


class FakePWM:
    def __init__(self):
        self.duties = []
        self.frequency = None

    def freq(self, f=None):
        if f is None:
            return self.frequency
        self.frequency = f

    def duty_u16(self, d=None):
        if d is None:
            return self.duties[-1] if self.duties else 0
        if not 0 <= d <= 65535:
            raise ValueError("duty out of range")
        self.duties.append(d)


class FakePin:
    def __init__(self):
        self.values = []

    def value(self, v=None):
        if v is None:
            return self.values[-1] if self.values else 0
        self.values.append(v)
