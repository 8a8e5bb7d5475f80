# Board profiles: the pins of each supported board. Selected by "board" in config.json.
#
# Motor drivers: "drv8833" (two PWM inputs per motor) or "drv8876" (phase pin + PWM enable);
# both hold their inputs low with internal pull-downs, so a floating MCU pin keeps a motor off.
# No motor is energised by a pin's reset state: on the ESP32 the enables avoid the strapping
# pins that are pulled up at reset (GPIO0, 5, 15) and MTMS (GPIO14); phases may use them.
# Battery: an ADC pin behind a divider (battery = pin voltage * battery_divider); the ESP32s
# read it with 11 dB attenuation (up to about 2.45 V linear) through the calibrated read_uv(),
# the RP2040 as read_u16() of 3.3 V full scale.

BOARDS = {
    # Unexpected Maker TinyPICO (ESP32-PICO-D4), three DRV8876 carriers: the 2026 lab robot
    "tinypico": {
        "mcu": "esp32",
        "motor_driver": "drv8876",
        "motors": ((25, 26), (15, 27), (14, 4)),  # (phase, enable) per motor
        "i2c": (0, 22, 21),  # (id, scl, sda)
        "battery_adc": 35,
        "battery_divider": 2.0,  # 100k/100k
        "uart": (1, 33, 32),  # (id, tx, rx) for a serial radio
    },
    # Espressif ESP32-S3-DevKitC-1 with a DRV8833 dual bridge plus one half of a second
    "esp32s3": {
        "mcu": "esp32s3",
        "motor_driver": "drv8833",
        "motors": ((4, 5), (6, 7), (15, 16)),  # (in1, in2) per motor
        "i2c": (0, 9, 8),
        "battery_adc": 1,
        "battery_divider": 2.0,
        "uart": (1, 17, 18),
    },
    # Raspberry Pi Pico W (RP2040) with two DRV8833 bridges
    "picow": {
        "mcu": "rp2",
        "motor_driver": "drv8833",
        "motors": ((2, 3), (4, 5), (6, 7)),
        "i2c": (0, 9, 8),
        "battery_adc": 28,
        "battery_divider": 2.0,  # 100k/100k on GPIO28 (not VSYS on GPIO29, whose divider is 3)
        "uart": (0, 0, 1),
    },
    # no MCU quirks: the MicroPython unix port, for tests and the firmware-in-the-loop simulator
    "virtual": {
        "mcu": "unix",
        "motor_driver": "drv8833",
        "motors": ((0, 1), (2, 3), (4, 5)),
        "i2c": (0, 9, 8),
        "battery_adc": 28,
        "battery_divider": 2.0,
        "uart": None,
    },
}

LINKS = ("usb", "uart", "tcp")

DEFAULTS = {
    "board": "tinypico",
    "link": "usb",
    "baud": 115200,
    "tcp_port": 7777,
    "tcp_host": "0.0.0.0",
    "wifi_ssid": "",
    "wifi_password": "",
    "link_timeout_ms": 250,
    "telemetry_hz": 50,
    "pwm_hz": 20000,
    "kick_ms": 200,
    # the authors' spinup_motor: a motor whose |speed| is above 12 of 127 starts at full speed
    "kick_threshold": 12,
    # a set_speeds with ttl_ms 0 stops by itself after this long, heartbeats or not
    "default_ttl_ms": 10000,
    "low_battery_v": 3.3,
    "name": "strut",
    "imu_rate_hz": 200,
}

RANGES = {"baud": (1200, 1000000), "tcp_port": (1, 65535), "link_timeout_ms": (50, 250),
          "telemetry_hz": (0, 500), "pwm_hz": (100, 100000), "kick_ms": (0, 1000),
          "kick_threshold": (0, 127), "default_ttl_ms": (100, 60000),
          "imu_rate_hz": (50, 500)}
NAME_MAX = 32


def check_config(cfg):
    """The config with defaults filled in; ValueError naming the bad key otherwise."""
    if not isinstance(cfg, dict):
        raise ValueError("the config must be a JSON object")
    out = dict(DEFAULTS)
    for key in cfg:
        if key == "motor_pins":
            continue  # derived from the board, below
        if key not in DEFAULTS:
            raise ValueError("unknown config key %r; keys: %s"
                             % (key, ", ".join(sorted(DEFAULTS))))
        out[key] = cfg[key]
    if out["board"] not in BOARDS:
        raise ValueError("board must be one of %s, got %r"
                         % (", ".join(sorted(BOARDS)), out["board"]))
    if out["link"] not in LINKS:
        raise ValueError("link must be one of %s, got %r" % (", ".join(LINKS), out["link"]))
    for key in RANGES:
        lo, hi = RANGES[key]
        v = out[key]
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            raise ValueError("%s must be an integer in %d..%d, got %r" % (key, lo, hi, v))
    v = out["low_battery_v"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 5.1:
        raise ValueError("low_battery_v must be a number in 0..5.1, got %r" % (v,))
    name = out["name"]
    if not isinstance(name, str) or not 1 <= len(name) <= NAME_MAX or not all(
            32 <= ord(c) < 127 for c in name):
        raise ValueError("name must be 1 to %d printable ASCII characters, got %r"
                         % (NAME_MAX, name))
    for key in ("wifi_ssid", "wifi_password", "tcp_host"):
        if not isinstance(out[key], str):
            raise ValueError("%s must be a string" % key)
    if out["link"] == "uart" and BOARDS[out["board"]]["uart"] is None:
        raise ValueError("board %s has no UART: link usb or tcp" % out["board"])
    if out["link"] == "tcp" and not out["wifi_ssid"] and BOARDS[out["board"]]["mcu"] != "unix":
        raise ValueError("link tcp needs wifi_ssid")
    b = BOARDS[out["board"]]
    # what boot.py needs before anything else is loaded: the pins that drive the motors
    out["motor_pins"] = [p for pair in b["motors"] for p in pair]
    return out
