# machine, for a strut board that is the MicroPython unix port: strict virtual hardware.
#
# The firmware runs unchanged on the unix port with this module in front of the built-in one
# (MICROPYPATH lists this folder). It behaves as the machine module of the MCU it stands for
# ($VBOARD_MCU: esp32, esp32s3, rp2 or unix) is documented to, and as strictly:
# - Pin and PWM writes go to the world with no filtering; the world knows each pin's reset
#   state (ESP32 strapping pins pulled up or down) and records every write with its time.
# - ADC returns raw counts of the voltage the world puts on the pin: read_u16() 0..65535 from a
#   12-bit converter; on the ESP32s the attenuation defaults to 0 dB (about 1 V full scale, as
#   MicroPython did before 1.26) and read_uv() gives calibrated microvolts within its range.
# - WDT cannot be stopped once started (there is no deinit), and the world resets the board when
#   it is not fed in time; reset_cause() tells why this start happened.
# - I2C transfers are served by the world's devices (an MPU-6050); no device: OSError(ENODEV).
# - reset() is a hard reset: the world powers the board down and up again.
#
# The world is the process that plays the board's surroundings (host/tensegrity/vboard/): a
# UNIX socket at $VBOARD_WORLD, one text line per event or request.

import os
import socket
import struct

_MCU = os.getenv("VBOARD_MCU") or "unix"
if _MCU not in ("esp32", "esp32s3", "rp2", "unix"):
    raise ImportError("VBOARD_MCU must be esp32, esp32s3, rp2 or unix, got %r" % _MCU)

# reset causes, with the values of the esp32 port (rp2 uses the same for the two it has)
PWRON_RESET = 1
HARD_RESET = 2
WDT_RESET = 3
DEEPSLEEP_RESET = 4
SOFT_RESET = 5


def _connect():
    path = os.getenv("VBOARD_WORLD")
    if not path:
        raise ImportError("this machine module is a virtual board's hardware: run the firmware "
                          "through its world (tensegrity sim board), not on its own")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(struct.pack("H", socket.AF_UNIX) + path.encode() + b"\0")
    return s


_world = _connect()


def _say(line):
    _world.write(line.encode() + b"\n")


def _ask(line):
    _world.write(line.encode() + b"\n")
    answer = _world.readline()
    if not answer:
        raise OSError(5)  # EIO: the world went away
    answer = answer.decode().strip()
    if answer.startswith("E "):
        raise OSError(int(answer[2:]))
    return answer


_say("H %s" % _MCU)


def reset_cause():
    return int(os.getenv("VBOARD_RESET_CAUSE") or PWRON_RESET)


def reset():
    _say("R")
    while True:  # the world ends this process; a board does not come back from reset()
        _world.readline()


def soft_reset():
    raise SystemExit  # the unix port's way out; the world restarts it as a soft reboot


def unique_id():
    return bytes.fromhex(os.getenv("VBOARD_UID") or "0000000000000000")


def freq(hz=None):
    if hz is None:
        return 240000000 if _MCU.startswith("esp32") else 125000000
    _say("Q %d" % hz)


def idle():
    pass


def _pin_id(pin):
    return pin.id if isinstance(pin, Pin) else int(pin)


class Pin:
    IN = 1
    OUT = 3
    OPEN_DRAIN = 7
    PULL_UP = 2
    PULL_DOWN = 1

    def __init__(self, id, mode=-1, pull=-1, value=None):
        self.id = int(id)
        self._mode = None
        self._value = 0
        if mode != -1 or value is not None:
            self.init(mode, pull, value)

    def init(self, mode=-1, pull=-1, value=None):
        if value is not None:
            self._value = 1 if value else 0
        if mode != -1:
            self._mode = mode
        _say("P %d %s %s %s" % (self.id, self._mode, pull, "-" if value is None else self._value))

    def value(self, v=None):
        if v is None:
            return self._value
        self._value = 1 if v else 0
        _say("V %d %d" % (self.id, self._value))

    def on(self):
        self.value(1)

    def off(self):
        self.value(0)

    def __call__(self, v=None):
        return self.value(v)


class PWM:
    def __init__(self, pin, freq=None, duty_u16=None):
        self.pin = _pin_id(pin)
        self._freq = 5000 if freq is None else freq
        self._duty = 0 if duty_u16 is None else duty_u16
        self._check(self._duty)
        _say("W %d %d %d" % (self.pin, self._freq, self._duty))

    @staticmethod
    def _check(d):
        if not 0 <= d <= 65535:
            raise ValueError("duty_u16 must be from 0 to 65535")

    def freq(self, f=None):
        if f is None:
            return self._freq
        if not 1 <= f <= 40000000:
            raise ValueError("frequency out of range")
        self._freq = f
        _say("F %d %d" % (self.pin, f))

    def duty_u16(self, d=None):
        if d is None:
            return self._duty
        self._check(d)
        self._duty = d
        _say("D %d %d" % (self.pin, d))

    def deinit(self):
        self._duty = 0
        _say("D %d 0" % self.pin)


# ADC: a 12-bit converter; full scale by attenuation on the ESP32s, 3.3 V elsewhere
_ESP32_FULL_SCALE_V = (1.1, 1.47, 2.2, 3.1)  # 0, 2.5, 6, 11 dB (saturation, not linear range)
_ESP32_LINEAR_V = (0.95, 1.25, 1.75, 2.45)


class ADC:
    ATTN_0DB = 0
    ATTN_2_5DB = 1
    ATTN_6DB = 2
    ATTN_11DB = 3

    def __init__(self, pin, atten=None):
        self.pin = _pin_id(pin)
        if _MCU.startswith("esp32"):
            self._atten = 0 if atten is None else atten
            if not 0 <= self._atten <= 3:
                raise ValueError("invalid attenuation")
        elif atten is not None:
            raise TypeError("unexpected keyword argument 'atten'")
        else:
            self._atten = None

    def atten(self, a):
        if self._atten is None:
            raise AttributeError("atten")
        if not 0 <= a <= 3:
            raise ValueError("invalid attenuation")
        self._atten = a

    def _volts(self):
        return float(_ask("A %d" % self.pin))

    def _raw12(self):
        v = self._volts()
        full = _ESP32_FULL_SCALE_V[self._atten] if self._atten is not None else 3.3
        raw = int(v / full * 4095 + 0.5)
        return 0 if raw < 0 else (4095 if raw > 4095 else raw)

    def read_u16(self):
        raw = self._raw12()
        return (raw << 4) | (raw >> 8)

    def read(self):
        if self._atten is None:
            raise AttributeError("read")
        return self._raw12()

    def read_uv(self):
        if self._atten is None:
            raise AttributeError("read_uv")
        v = self._volts()
        v = min(max(v, 0.0), _ESP32_FULL_SCALE_V[self._atten])
        return int(v * 1000 + 0.5) * 1000  # calibrated, with millivolt resolution


class WDT:
    """Cannot be stopped: there is no deinit, and a second WDT only changes the timeout."""

    def __init__(self, id=0, timeout=5000):
        if id != 0:
            raise ValueError("WDT id must be 0")
        if timeout <= 0:
            raise ValueError("WDT timeout too short")
        if _MCU == "rp2" and timeout > 8388:
            raise ValueError("timeout exceeds 8388")
        _say("T %d" % timeout)

    def feed(self):
        _say("f")


class Timer:
    """A periodic or one-shot timer whose callback runs while the REPL waits or a script runs,
    as the ports' scheduled (soft) timers do; it ends with deinit() and at any reset. The ids
    are the port's: 0..3 (hardware timers) on the ESP32s, -1 (virtual) on the RP2040."""

    ONE_SHOT = 0
    PERIODIC = 1

    def __init__(self, id=-1, **kwargs):
        valid = (0, 1, 2, 3) if _MCU.startswith("esp32") else (-1,)
        if id not in valid:
            raise ValueError("Timer doesn't exist")
        self._gen = 0
        if kwargs:
            self.init(**kwargs)

    def init(self, mode=PERIODIC, period=-1, freq=-1, callback=None):
        import _thread

        if freq > 0:
            period = 1000 // freq
        if period <= 0:
            raise ValueError("period must be positive")
        self._gen += 1
        _thread.start_new_thread(self._run, (self._gen, mode, period, callback))

    def _run(self, gen, mode, period, callback):
        import time

        while True:
            time.sleep_ms(period)
            if self._gen != gen:
                return
            if callback is not None:
                callback(self)
            if mode == Timer.ONE_SHOT:
                return

    def deinit(self):
        self._gen += 1


class I2C:
    """Transfers go to the world's devices; `timeout` (us, the ports' default 50 ms) is how
    long a transfer on a stuck bus blocks before OSError(ETIMEDOUT)."""

    def __init__(self, id=0, scl=None, sda=None, freq=400000, timeout=50000):
        self.id = id
        self.freq = freq
        if timeout <= 0:
            raise ValueError("timeout must be positive")
        self.timeout = timeout

    def readfrom_mem_into(self, addr, memaddr, buf, addrsize=8):
        data = bytes.fromhex(_ask("I %d %d %d %d" % (addr, memaddr, len(buf), self.timeout)))
        for i in range(len(buf)):
            buf[i] = data[i]

    def readfrom_mem(self, addr, memaddr, nbytes, addrsize=8):
        buf = bytearray(nbytes)
        self.readfrom_mem_into(addr, memaddr, buf)
        return buf

    def writeto_mem(self, addr, memaddr, buf, addrsize=8):
        _ask("J %d %d %s %d" % (addr, memaddr, bytes(buf).hex() or "-", self.timeout))

    def scan(self):
        answer = _ask("K")
        return [int(a) for a in answer.split()] if answer else []


class UART:
    def __init__(self, *args, **kwargs):
        raise OSError(19)  # ENODEV: the virtual board's serial is its USB (stdio) or TCP
