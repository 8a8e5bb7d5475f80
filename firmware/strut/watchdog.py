# The watchdog outside the firmware: at the REPL, fed by a timer.
#
# A watchdog once started cannot be stopped on an ESP32 or an RP2040 (MicroPython's
# machine.WDT has no deinit) and it runs on through a soft reset, where timers end. So every
# way into the REPL from a running board (the REPL's knock that mpremote sends, an error in
# the firmware, a soft reset from mpremote's raw REPL) must find it fed: boot.py starts it
# here with a timer that feeds it, the firmware stops the timer and feeds it from its own task
# (a firmware that hangs is reset within 2 s), and gives the feeding back to a timer when it
# hands the board to the REPL. In maintenance mode nothing starts it.
import machine

# the REPL's timeout: long enough for a flash write or a busy script, within the RP2040's
# 8388-ms limit
REPL_TIMEOUT_MS = 8000
_FEED_MS = 1000
_timer = None
_wdt = None


def keep_fed():
    """Start the watchdog (or set its timeout, if it runs) and feed it from a timer."""
    global _timer, _wdt
    stop_feeding()
    _wdt = machine.WDT(timeout=REPL_TIMEOUT_MS)
    try:
        _timer = machine.Timer(-1)  # a virtual timer (RP2040)
    except ValueError:
        _timer = machine.Timer(0)  # the ESP32 ports have hardware timers 0..3 only
    _timer.init(mode=machine.Timer.PERIODIC, period=_FEED_MS, callback=_feed)
    return _wdt


def _feed(t):
    _wdt.feed()


def stop_feeding():
    """The timer stops; the watchdog runs on, for whoever feeds it now."""
    global _timer
    if _timer is not None:
        _timer.deinit()
        _timer = None
