# Runs at boot after boot.py: the strut board's firmware (strut/startup.py), unless the board is
# in maintenance mode (the file `maintenance` exists: tensegrity flash is updating it), in which
# case it stays in the REPL with neither the app nor the watchdog running.
import sys

_path = "strut" if sys.platform == "linux" else "/strut"
if _path not in sys.path:
    sys.path.append(_path)


def _maintenance():
    import os

    try:
        os.stat("maintenance")
        return True
    except OSError:
        return False


if _maintenance():
    print("strut: maintenance mode: the firmware is not started (remove 'maintenance' to run)")
else:
    import startup  # noqa: F401
