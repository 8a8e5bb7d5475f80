# Board profiles: the pins of each supported board. Selected by "board" in /config.json.
#
# Motor drivers: "drv8833" (two PWM inputs per motor) or "drv8876" (phase pin + PWM enable).
# Battery: an ADC pin behind a divider (volts = reading * scale).

BOARDS = {
    # Unexpected Maker TinyPICO (ESP32-PICO-D4), three DRV8876 carriers: the 2026 lab robot
    "tinypico": {
        "mcu": "esp32",
        "motor_driver": "drv8876",
        "motors": ((25, 26), (27, 15), (14, 4)),  # (phase, enable) per motor
        "i2c": (0, 22, 21),  # (id, scl, sda)
        "battery_adc": 35,
        "battery_scale": 3.3 / 4095 * 2.0,
        "uart": (1, 33, 32),  # (id, tx, rx) for a serial radio
        "wdt": True,
    },
    # Espressif ESP32-S3-DevKitC-1 with a DRV8833 dual bridge plus one half of a second
    "esp32s3": {
        "mcu": "esp32s3",
        "motor_driver": "drv8833",
        "motors": ((4, 5), (6, 7), (15, 16)),  # (in1, in2) per motor
        "i2c": (0, 9, 8),
        "battery_adc": 1,
        "battery_scale": 3.3 / 4095 * 2.0,
        "uart": (1, 17, 18),
        "wdt": True,
    },
    # Raspberry Pi Pico W (RP2040) with two DRV8833 bridges
    "picow": {
        "mcu": "rp2",
        "motor_driver": "drv8833",
        "motors": ((2, 3), (4, 5), (6, 7)),
        "i2c": (0, 9, 8),
        "battery_adc": 28,
        "battery_scale": 3.3 / 65535 * 3.0,
        "uart": (0, 0, 1),
        "wdt": True,
    },
    # no hardware: the MicroPython unix port, for tests and the firmware-in-the-loop simulator
    "virtual": {
        "mcu": "unix",
        "motor_driver": "drv8833",
        "motors": ((0, 1), (2, 3), (4, 5)),
        "i2c": None,
        "battery_adc": None,
        "battery_scale": 0.0,
        "uart": None,
        "wdt": False,
    },
}

LINKS = ("usb", "uart", "tcp")

DEFAULTS = {
    "board": "tinypico",
    "link": "usb",
    "baud": 115200,
    "tcp_port": 7777,
    "wifi_ssid": "",
    "wifi_password": "",
    "link_timeout_ms": 250,
    "telemetry_hz": 50,
    "pwm_hz": 20000,
    "kick_ms": 200,
    "kick_threshold": 30,
    "low_battery_v": 3.3,
    "name": "strut",
}


def check_config(cfg):
    """The config with defaults filled in; ValueError naming the bad key otherwise."""
    out = dict(DEFAULTS)
    for key in cfg:
        if key not in DEFAULTS:
            raise ValueError("unknown config key %r; keys: %s"
                             % (key, ", ".join(sorted(DEFAULTS))))
        out[key] = cfg[key]
    if out["board"] not in BOARDS:
        raise ValueError("board must be one of %s, got %r"
                         % (", ".join(sorted(BOARDS)), out["board"]))
    if out["link"] not in LINKS:
        raise ValueError("link must be one of %s, got %r" % (", ".join(LINKS), out["link"]))
    ranges = {"baud": (1200, 1000000), "tcp_port": (1, 65535), "link_timeout_ms": (50, 250),
              "telemetry_hz": (0, 500), "pwm_hz": (100, 100000), "kick_ms": (0, 1000),
              "kick_threshold": (0, 100)}
    for key in ranges:
        lo, hi = ranges[key]
        v = out[key]
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            raise ValueError("%s must be an integer in %d..%d, got %r" % (key, lo, hi, v))
    if out["board"] == "virtual" and out["link"] == "uart":
        raise ValueError("the virtual board has no UART: link usb or tcp")
    if out["link"] == "tcp" and not out["wifi_ssid"] and out["board"] != "virtual":
        raise ValueError("link tcp needs wifi_ssid")
    return out
