# The firmware's start: the config, the board's hardware, the watchdog, then tasks.run().
# main.py imports this module; its code is part of the firmware, so an update replaces it with
# the rest of strut/ at once.
import json

import machine
from boards import BOARDS, check_config

# why the board restarts, for the next host (SPEC.md 4): the cause machine.reset_cause() gives,
# and what the firmware wrote in RESET_NOTE before a reset it made itself
RESET_NOTE = "reset.why"
# why the firmware could not start, for a host or tensegrity flash to read (cannot_start)
START_ERROR = "strut.err"
# the longest an I2C transfer may block the loop, us (the ports' default is 50 ms, a fifth of
# the link-loss timeout): an MPU-6050 read at 400 kHz takes 0.4 ms, and a stuck bus must not
# delay the link-loss stop past its deadline (SPEC.md 4)
_I2C_TIMEOUT_US = 2000
_FAULT_WATCHDOG_RESET = 2
_FAULT_RESET = 9


def load_config():
    for path in ("strut/config.json", "config.json"):
        try:
            with open(path) as f:
                return check_config(json.load(f))
        except OSError:
            continue
    return check_config({})


def _battery(b):
    """A callable giving the battery voltage, read as each port documents its ADC."""
    divider = b["battery_divider"]
    pin = machine.Pin(b["battery_adc"])
    if b["mcu"].startswith("esp32"):
        # 11 dB: about 150 mV to 2.45 V linear; read_uv() applies the eFuse calibration
        adc = machine.ADC(pin, atten=machine.ADC.ATTN_11DB)
        return lambda: adc.read_uv() * divider / 1e6
    adc = machine.ADC(pin)  # RP2040 (and the unix board): 0..3.3 V as 0..65535
    return lambda: adc.read_u16() * 3.3 / 65535 * divider


def build(cfg, reboot):
    from app import Board
    from motors import DRV8833, DRV8876, Motors

    b = BOARDS[cfg["board"]]
    hw = machine
    pwm_hz = cfg["pwm_hz"]
    drivers = []
    for pins in b["motors"]:
        if b["motor_driver"] == "drv8876":
            drivers.append(
                DRV8876(
                    hw.Pin(pins[0], hw.Pin.OUT, value=0),
                    hw.PWM(hw.Pin(pins[1]), freq=pwm_hz, duty_u16=0),
                    pwm_hz,
                )
            )
        else:
            drivers.append(
                DRV8833(
                    hw.PWM(hw.Pin(pins[0]), freq=pwm_hz, duty_u16=0),
                    hw.PWM(hw.Pin(pins[1]), freq=pwm_hz, duty_u16=0),
                    pwm_hz,
                )
            )
    motors = Motors(drivers, cfg["kick_ms"], cfg["kick_threshold"])
    imu = odometry = None
    try:
        from mpu6050 import MPU6050
        from odometry import Odometry

        i2c_id, scl, sda = b["i2c"]
        imu = MPU6050(
            hw.I2C(i2c_id, scl=hw.Pin(scl), sda=hw.Pin(sda), freq=400000, timeout=_I2C_TIMEOUT_US),
            rate_hz=cfg["imu_rate_hz"],
        )
        odometry = Odometry()
    except Exception as e:  # noqa: BLE001 - whatever the bus or the chip does: run without it
        print("IMU:", e)
    battery = _battery(b) if b["battery_adc"] is not None else None
    uid = int.from_bytes(hw.unique_id(), "little") & 0xFFFFFFFFFFFFFFFF
    if cfg["link"] == "uart":
        from links import UartLink

        uart_id, tx, rx = b["uart"]
        link = UartLink(hw.UART(uart_id, cfg["baud"], tx=tx, rx=rx), cfg["baud"])
    elif cfg["link"] == "tcp":
        import network
        from links import TcpLink

        wlan = network.WLAN(network.STA_IF)
        wlan.active(True)
        wlan.connect(cfg["wifi_ssid"], cfg["wifi_password"])
        link = TcpLink(cfg["tcp_port"], cfg["tcp_host"])
    else:
        from links import StdioLink

        link = StdioLink()
    if cfg["link"] != "usb":
        import micropython

        micropython.kbd_intr(3)  # the USB serial is only the REPL's: Ctrl-C is Ctrl-C
    boot_fault = reset_fault(machine.reset_cause(), take_note())
    return Board(
        link,
        motors,
        imu,
        odometry,
        battery,
        uid,
        cfg["name"],
        cfg["link_timeout_ms"],
        cfg["telemetry_hz"],
        cfg["low_battery_v"],
        cfg["default_ttl_ms"],
        boot_fault,
        reboot,
        _auth(),
    )


def take_note():
    """What the firmware wrote before the reset it made itself (read once, then removed)."""
    import os

    try:
        with open(RESET_NOTE) as f:
            note = f.read().strip()
        os.remove(RESET_NOTE)
        return note
    except OSError:
        return ""


def leave_note(note):
    try:
        with open(RESET_NOTE, "w") as f:
            f.write(note)
    except OSError:
        pass  # a full or failing filesystem: the next host is told of an unexplained reset


def reset_fault(cause, note):
    """(fault code, detail) for the start after a reset, or None for a start nobody needs
    telling about: power-on, and the resets that were asked for (maintenance, an update).

    The note comes first: the RP2040 resets through its watchdog, so machine.reset() reads
    back as WDT_RESET there, and only the note tells a reset the firmware made from one its
    watchdog made. A reset the supervisor made (note "task N"): fault 9 with the cause in the
    low byte of its detail and 1 + that task in the high byte. Otherwise the watchdog: fault
    2; power-on: nothing; any other cause (a reset button, mpremote reset): fault 9."""
    if note in ("maintenance", "update"):
        return None
    if note.startswith("task "):
        return (_FAULT_RESET, ((int(note[5:]) + 1) << 8) | (cause & 0xFF))
    if cause == machine.WDT_RESET:
        return (_FAULT_WATCHDOG_RESET, 0)
    if cause == machine.PWRON_RESET:
        return None
    return (_FAULT_RESET, cause & 0xFF)


def _auth():
    """With tensegrity.key (written by tensegrity flash): signed commands only (SPEC.md 7). A
    change of key that flash committed is carried out first (keyswitch.py)."""
    import os

    import keyswitch

    keyswitch.finish()
    try:
        os.stat("tensegrity.key")
    except OSError:
        return None  # no key: unsigned commands, as in protocol 1.0
    from auth import Auth, load_key

    try:
        return Auth(load_key())
    except ValueError as e:  # a key file cut short: signed all the same, by a key nobody has
        return Auth(None, why="%s: every command is refused until tensegrity flash writes "
                    "the key again" % e)


def enter_maintenance():
    """Motors off, then a hard reset into maintenance mode (no app, no watchdog: a reset is
    the only way to stop a started watchdog)."""
    with open("maintenance", "w") as f:
        f.write("tensegrity flash\n")
    leave_note("maintenance")
    machine.reset()


def _release(cfg):
    """The board runs from here on with what it built: the tables it was built from go."""
    import gc

    import boards
    import codec

    codec.release_schema()
    for name in ("BOARDS", "DEFAULTS", "RANGES"):
        setattr(boards, name, None)
    gc.collect()


class _Off:
    """A motor output that is never driven: the board that cannot start has none it trusts."""

    def set(self, speed):
        pass


def cannot_start(error):
    """The firmware's setup failed (a config cut short, a TCP port taken, a pin the board does
    not have): motors off (boot.py drove their pins low; nothing drives them now), the reason
    in START_ERROR, on the console, and on the USB link to every host that talks the protocol:
    each command is refused (nack 8) and each get_info is answered info, identity and a log
    frame that says why (SPEC.md 4). The watchdog runs as ever: a hang still resets."""
    from app import Board
    from links import StdioLink
    from motors import Motors

    why = "the firmware cannot start: %s: %s" % (type(error).__name__, error)
    print("strut:", why)
    try:
        with open(START_ERROR, "w") as f:
            f.write(why + "\n")
    except OSError:
        pass
    uid = int.from_bytes(machine.unique_id(), "little") & 0xFFFFFFFFFFFFFFFF
    board = Board(StdioLink(), Motors([_Off(), _Off(), _Off()]), board_id=uid, telemetry_hz=0)
    board.broken = why
    return board


def _started():
    import os

    try:
        os.remove(START_ERROR)  # the firmware did start: what stopped it last time is past
    except OSError:
        pass


def main():
    import asyncio

    import watchdog
    from tasks import run

    try:
        cfg = load_config()
        board = build(cfg, enter_maintenance)
        _started()
    except Exception as e:  # noqa: BLE001 - whatever it was, the board says so and stays safe
        cfg = {"imu_rate_hz": 200}
        board = cannot_start(e)
    # the firmware feeds the watchdog from its task: a firmware that hangs is reset in 2 s
    watchdog.stop_feeding()
    wdt = machine.WDT(timeout=2000)
    _release(cfg)
    try:
        asyncio.run(run(board, wdt, cfg["imu_rate_hz"]))
    except Exception as e:  # run() gave up on a task: tell, reset, tell the next host why
        print("strut: stopped:", type(e).__name__, e)
        board.stop()
        leave_note("task %d" % (board.gave_up or 0))
        machine.reset()
    finally:  # to the REPL (its knock, Ctrl-C): motors off, the watchdog fed by a timer
        board.stop()
        watchdog.keep_fed()


main()
