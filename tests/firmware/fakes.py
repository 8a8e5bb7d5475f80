# Fake hardware for the firmware's tests under MicroPython: I2C with registers, PWM, pins, clock.


class FakeI2C:
    """Serves a register file per address; readfrom_mem_into reads consecutive registers."""

    def __init__(self):
        self.regs = {}
        self.writes = []

    def device(self, address, regs):
        self.regs[address] = regs

    def readfrom_mem_into(self, address, reg, buf):
        if address not in self.regs:
            raise OSError(19)  # ENODEV, as machine.I2C raises for no ACK
        r = self.regs[address]
        for i in range(len(buf)):
            buf[i] = r.get(reg + i, 0)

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
