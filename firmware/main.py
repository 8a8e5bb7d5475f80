# Runs at boot after boot.py: the strut board's firmware (see strut/app.py).
import json
import sys

sys.path.append("strut" if sys.platform == "linux" else "/strut")

from boards import BOARDS, check_config  # noqa: E402


def load_config():
    try:
        with open("config.json") as f:
            return check_config(json.load(f))
    except OSError:
        return check_config({})


def build(cfg):
    from app import Board
    from motors import DRV8833, DRV8876, Motors

    b = BOARDS[cfg["board"]]
    if b["mcu"] == "unix":
        import virtual_hw as hw
    else:
        import machine as hw
    pwm_hz = cfg["pwm_hz"]
    drivers = []
    for pins in b["motors"]:
        if b["motor_driver"] == "drv8876":
            drivers.append(DRV8876(hw.Pin(pins[0], hw.Pin.OUT),
                                   hw.PWM(hw.Pin(pins[1]), freq=pwm_hz, duty_u16=0), pwm_hz))
        else:
            drivers.append(DRV8833(hw.PWM(hw.Pin(pins[0]), freq=pwm_hz, duty_u16=0),
                                   hw.PWM(hw.Pin(pins[1]), freq=pwm_hz, duty_u16=0), pwm_hz))
    motors = Motors(drivers, cfg["kick_ms"], cfg["kick_threshold"])
    imu = odometry = battery = None
    uid = 0
    if b["mcu"] != "unix":
        try:
            from mpu6050 import MPU6050
            from odometry import Odometry

            i2c_id, scl, sda = b["i2c"]
            imu = MPU6050(hw.I2C(i2c_id, scl=hw.Pin(scl), sda=hw.Pin(sda), freq=400000))
            odometry = Odometry()
        except OSError as e:
            print("IMU:", e)
        adc = hw.ADC(hw.Pin(b["battery_adc"]))
        scale = b["battery_scale"]

        def battery():
            return adc.read_u16() * scale

        uid = int.from_bytes(hw.unique_id(), "little") & 0xFFFFFFFFFFFFFFFF
    if cfg["link"] == "uart":
        from links import UartLink

        uart_id, tx, rx = b["uart"]
        link = UartLink(hw.UART(uart_id, cfg["baud"], tx=tx, rx=rx))
    elif cfg["link"] == "tcp":
        from links import TcpLink

        if b["mcu"] != "unix":
            import network

            wlan = network.WLAN(network.STA_IF)
            wlan.active(True)
            wlan.connect(cfg["wifi_ssid"], cfg["wifi_password"])
        link = TcpLink(cfg["tcp_port"])
    else:
        from links import StdioLink

        link = StdioLink()
    return Board(link, motors, imu, odometry, battery, uid, cfg["name"], cfg["link_timeout_ms"],
                 cfg["telemetry_hz"], cfg["low_battery_v"])


def main():
    import asyncio

    from app import run

    cfg = load_config()
    board = build(cfg)
    wdt = None
    if BOARDS[cfg["board"]]["wdt"]:
        import machine

        wdt = machine.WDT(timeout=2000)
    try:
        asyncio.run(run(board, wdt))
    finally:
        board.stop()


main()
