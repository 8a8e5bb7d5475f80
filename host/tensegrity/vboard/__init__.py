"""A virtual strut board: the real firmware in the MicroPython unix port, and its world.

The firmware runs unchanged: main.py and strut/ from a board filesystem (a directory), with
`firmware/virtual/machine.py` standing in for the MCU's machine module. This module is the
world that hardware layer talks to (a UNIX socket), and it is as strict as a board:

- power-on: the interpreter starts with every pin in its reset state (the ESP32's strapping
  pins pulled up or down as its datasheet says, the RP2040's pins pulled down); boot.py and
  main.py run, and the board stays in its REPL when main.py ends, as a board does;
- every pin and PWM write is recorded with its time, so that a test can tell when a motor was
  energised (a DRV8876 with its enable high, a DRV8833 with one input high);
- the watchdog cannot be stopped: once started it survives soft resets, and when it is not fed
  in time the board is reset (the interpreter killed and started again, reset cause WDT);
  machine.reset() is a hard reset;
- the ADC reads the voltage the world sets (the battery behind the profile's divider);
- I2C is served by the world's devices: an MPU-6050 register model with the datasheet's
  offsets and noise;
- the USB serial is a pseudo-terminal whose other side relays to the interpreter. A 0x03 byte
  interrupts the firmware only while its Ctrl-C is enabled (micropython.kbd_intr(3)), exactly as
  a board's USB or UART REPL does; otherwise it is data. At the REPL prompt it is a character.

    python -m tensegrity.vboard ROOT [--mcu esp32] [--battery 3.9]
        prints the serial device, then serves until killed (tests run it in its own session)

    hardware.py   reset causes, pin pulls, board profiles, pin events, the MPU-6050 model
    board.py      VirtualBoard: the interpreter, its resets, watchdog, pins, I2C, ADC and links
    files.py      the unix port, the firmware on a board root, listen addresses
"""

from .board import VirtualBoard
from .files import (
    install_firmware,
    micropython_command,
    parse_listen,
    prepare_root,
    virtual_hardware_dir,
)
from .hardware import (
    CAUSES,
    HARD,
    PWRON,
    RESET_PULLS,
    SOFT,
    WDT,
    BoardProfile,
    Event,
    Mpu6050,
    VirtualBoardError,
)

__all__ = [
    "CAUSES",
    "HARD",
    "PWRON",
    "RESET_PULLS",
    "SOFT",
    "WDT",
    "BoardProfile",
    "Event",
    "Mpu6050",
    "VirtualBoard",
    "VirtualBoardError",
    "install_firmware",
    "micropython_command",
    "parse_listen",
    "prepare_root",
    "virtual_hardware_dir",
]
