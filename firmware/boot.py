# Runs first at every reset, before anything else is loaded or compiled: every motor pin is
# driven to its off state (low: a DRV8876 disabled, a DRV8833 coasting). The pins come from
# the config tensegrity flash wrote; an update interrupted half-way is completed or rolled back.
import json

import micropython
from machine import Pin

# 0x03 is an ordinary byte of the protocol's frames: a host talking to the board as it boots
# must not interrupt it. The firmware gives Ctrl-C back to the REPL once the link is idle.
micropython.kbd_intr(-1)


def _exists(path):
    import os

    try:
        os.stat(path)
        return True
    except OSError:
        return False


def _motor_pins():
    for path in ("strut/config.json", "strut.new/config.json", "strut.old/config.json"):
        try:
            with open(path) as f:
                return json.load(f).get("motor_pins", ())
        except (OSError, ValueError):
            pass
    return ()


for _p in _motor_pins():
    Pin(_p, Pin.OUT, value=0)


def _finish_update():
    # the switch of tensegrity flash: strut.new (complete once its MANIFEST is there) becomes
    # strut, the old firmware waits in strut.old until the new one has booted once
    import os

    if _exists("strut.new/MANIFEST") and not _exists("strut"):
        os.rename("strut.new", "strut")
    elif not _exists("strut") and _exists("strut.old"):
        os.rename("strut.old", "strut")


_finish_update()


def _keep_watchdog():
    # from here to the firmware's own feeding, and at the REPL after any soft reset, a timer
    # feeds the watchdog (strut/watchdog.py); in maintenance mode nothing starts it
    if _exists("maintenance"):
        return
    import sys

    path = "strut" if sys.platform == "linux" else "/strut"
    if path not in sys.path:
        sys.path.append(path)
    try:
        import watchdog
    except ImportError:
        return  # no firmware there yet
    watchdog.keep_fed()


_keep_watchdog()
