"""The virtual board's hardware as its datasheets have it: reset causes, the pins' pulls at
reset, the board profiles (pin maps, the battery's divider), the recorded pin events and the
MPU-6050 register model with the datasheet's offsets and noise."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import TensegrityError

#: reset causes, as the esp32 port numbers them
PWRON, HARD, WDT, SOFT = 1, 2, 3, 5


CAUSES = {PWRON: "power-on", HARD: "hard reset", WDT: "watchdog", SOFT: "soft reset"}


#: pins with a pull at reset: 1 pulled up, 0 pulled down (others float; the motor drivers'
#: own input pull-downs then hold them low). ESP32: the strapping pins of its datasheet
#: (section 2.4) and MTMS/MTCK; ESP32-S3: GPIO0 up, GPIO45/46 down; RP2040: every GPIO down.
RESET_PULLS: dict[str, dict[int, int]] = {
    "esp32": {0: 1, 2: 0, 4: 0, 5: 1, 12: 0, 13: 0, 14: 1, 15: 1},
    "esp32s3": {0: 1, 45: 0, 46: 0},
    "rp2": {},  # all pulled down: the default level 0 already says so
    "unix": {},
}


class VirtualBoardError(TensegrityError):
    """The virtual board could not be set up or started."""


@dataclass
class Event:
    t_s: float  # since the first power-on
    kind: str  # power-on, pin, pwm, duty, freq, wdt, reset, exit, hello
    pin: int = -1
    value: float = 0.0
    extra: str = ""
    #: which motors were energised just after this event
    energised: tuple[bool, ...] = ()


class Mpu6050:
    """An MPU-6050 on the I2C bus, from its register map (RM-MPU-6000A) and datasheet
    (PS-MPU-6000A): WHO_AM_I 0x68, asleep at power-on (PWR_MGMT_1 0x40, data registers read 0),
    full-scale ranges from ACCEL_CONFIG/GYRO_CONFIG, gyro zero-rate offsets within +-20 deg/s,
    accelerometer zero-g offsets within +-50 mg (x, y) and +-80 mg (z), white noise, and
    saturation at the int16 limits; and the digital low-pass filter that CONFIG (0x1A)
    DLPF_CFG selects (register map, 4.3): the data registers hold the filtered signal.

    A world that can sample the motion at the chip's internal rate calls feed() every
    millisecond (sim/board.py does, from the physics): the filter then sees the vibration as the
    chip does and the registers hold what it lets through. Without feed() each read samples
    the world once and the filter runs on those samples."""

    ADDRESS = 0x68
    #: DLPF_CFG -> (accelerometer bandwidth Hz, gyroscope bandwidth Hz), RM-MPU-6000A 4.3
    DLPF = {
        0: (260.0, 256.0),
        1: (184.0, 188.0),
        2: (94.0, 98.0),
        3: (44.0, 42.0),
        4: (21.0, 20.0),
        5: (10.0, 10.0),
        6: (5.0, 5.0),
        7: (260.0, 256.0),
    }

    def __init__(self, seed: int = 0, sample=None) -> None:
        rng = np.random.default_rng(seed)
        self.gyro_bias_dps = rng.uniform(-20.0, 20.0, 3)
        self.accel_bias_g = np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.08, 0.08)]
        self.gyro_noise_dps = 0.05  # total RMS noise, datasheet
        self.accel_noise_g = 0.0027  # 400 ug/sqrt(Hz) over the 44-Hz filter
        self.rng = np.random.default_rng(seed + 1)
        #: () -> (accel in g, gyro in deg/s), body frame; at rest and level by default
        self.sample = sample or (lambda: (np.array([0.0, 0.0, 1.0]), np.zeros(3)))
        self.regs = bytearray(128)
        #: transfers still to fail (EIO), as a glitch on the bus does: set it to inject one
        self.failing = 0
        self.power_on()

    def brown_out(self) -> None:
        """The supply dips below the chip's: it comes back as at power-on, asleep."""
        self.power_on()

    def _transfer(self) -> None:
        if self.failing > 0:
            self.failing -= 1
            import errno

            raise OSError(errno.EIO, "I2C transfer failed")

    def power_on(self) -> None:
        self.regs[:] = bytes(128)
        self.regs[0x6B] = 0x40  # SLEEP
        self.regs[0x75] = 0x68
        self._state: np.ndarray | None = None  # the filter's two stages, (2, 6)
        self._fed = False
        self._last_read: float | None = None

    def bandwidths(self) -> tuple[float, float]:
        return self.DLPF[self.regs[0x1A] & 7]

    def _filter(self, dt: float, x: np.ndarray) -> np.ndarray:
        """Two equal first-order stages per axis, -3 dB at the selected bandwidth (each stage's
        corner 1.554 times higher), the group delay of a two-pole filter; state kept."""
        if self._state is None:
            self._state = np.array([x, x], dtype=float)
            return x
        bw_a, bw_g = self.bandwidths()
        corner = np.r_[[bw_a] * 3, [bw_g] * 3] * 1.554
        alpha = 1.0 - np.exp(-2 * np.pi * corner * max(dt, 0.0))
        self._state[0] += alpha * (x - self._state[0])
        self._state[1] += alpha * (self._state[0] - self._state[1])
        return self._state[1].copy()

    def feed(self, dt: float, accel_g: np.ndarray, gyro_dps: np.ndarray) -> None:
        """One internal sample, dt after the last: the world's motion into the filter."""
        if self.regs[0x6B] & 0x40:
            self._state = None  # asleep: no conversions
            return
        self._fed = True
        self._filter(dt, np.r_[accel_g, gyro_dps])

    def read(self, reg: int, n: int) -> bytes:
        self._transfer()
        if 0x3B <= reg + n - 1 and reg <= 0x48:
            self._fill_data()
        return bytes(self.regs[(reg + i) & 0x7F] for i in range(n))

    def write(self, reg: int, data: bytes) -> None:
        self._transfer()
        for i, b in enumerate(data):
            r = (reg + i) & 0x7F
            if r == 0x75 or 0x3B <= r <= 0x48:
                continue  # read-only
            if r == 0x6B and b & 0x80:  # DEVICE_RESET
                self.power_on()
                continue
            self.regs[r] = b

    def _fill_data(self) -> None:
        if self.regs[0x6B] & 0x40:
            self.regs[0x3B:0x49] = bytes(14)  # asleep: no conversions
            return
        if self._fed and self._state is not None:
            filtered = self._state[1]
        else:
            import time

            now = time.monotonic()
            dt = 0.0 if self._last_read is None else now - self._last_read
            self._last_read = now
            accel_g, gyro_dps = self.sample()
            filtered = self._filter(dt, np.r_[accel_g, gyro_dps])
        accel_g, gyro_dps = filtered[:3], filtered[3:]
        a_fs = 2 << ((self.regs[0x1C] >> 3) & 3)  # 2, 4, 8, 16 g
        g_fs = 250 << ((self.regs[0x1B] >> 3) & 3)  # 250 ... 2000 deg/s
        a = np.asarray(accel_g) + self.accel_bias_g + self.rng.normal(0, self.accel_noise_g, 3)
        g = np.asarray(gyro_dps) + self.gyro_bias_dps + self.rng.normal(0, self.gyro_noise_dps, 3)
        raw = np.r_[a * 32768 / a_fs, -3920.0, g * 32768 / g_fs]  # temperature: 25 C
        raw = np.clip(np.round(raw), -32768, 32767).astype(int)
        out = bytearray()
        for v in raw:
            out += int(v & 0xFFFF).to_bytes(2, "big")
        self.regs[0x3B:0x49] = out


@dataclass
class PinState:
    output: bool = False
    value: int = 0
    pwm_duty: int | None = None  # a PWM on the pin: its duty (0..65535)


@dataclass
class BoardProfile:
    """What the world needs of a board profile (firmware/strut/boards.py)."""

    name: str
    mcu: str
    driver: str
    motor_pins: tuple[tuple[int, int], ...]
    battery_adc: int | None
    battery_divider: float
    reset_levels: dict[int, int] = field(default_factory=dict)

    @classmethod
    def load(cls, name: str) -> BoardProfile:
        from tensegrity_firmware.strut.boards import BOARDS

        if name not in BOARDS:
            raise VirtualBoardError(f"no board profile {name!r}; profiles: {', '.join(BOARDS)}")
        b = BOARDS[name]
        return cls(
            name=name,
            mcu=b["mcu"],
            driver=b["motor_driver"],
            motor_pins=tuple(tuple(p) for p in b["motors"]),
            battery_adc=b.get("battery_adc"),
            battery_divider=float(b.get("battery_divider", 1.0)),
            reset_levels=dict(RESET_PULLS.get(b["mcu"], {})),
        )
