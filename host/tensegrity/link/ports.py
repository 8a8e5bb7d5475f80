"""Why a serial port or pyserial URL did not open, as one line a user can act on.

pyserial's own text nests the OS error in its message ("[Errno 2] could not open port X:
[Errno 2] No such file or directory: 'X'"); the robots, the tether and `tensegrity flash`
say instead what is wrong and what to do."""

from __future__ import annotations

import errno


def open_failure(port: str, e: BaseException) -> str:
    text = str(e)
    code = getattr(e, "errno", None)
    if code == errno.ENOENT or "No such file or directory" in text:
        return f"no serial port {port}: is the board plugged in (ls /dev/ttyACM* /dev/ttyUSB*)?"
    if code in (errno.EACCES, errno.EPERM) or "Permission denied" in text:
        return (
            f"{port} may not be opened by this user: join its group (often dialout: sudo "
            "usermod -aG dialout $USER, then log in again)"
        )
    if "Connection refused" in text:
        return f"nothing listens at {port}: is the board on (or tensegrity sim board running)?"
    if "timed out" in text:
        return f"{port} did not answer the connection (a board off the network?)"
    return f"cannot open {port}: {text}"
