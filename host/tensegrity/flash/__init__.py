"""`tensegrity flash`: put the firmware on a strut board, all or nothing, and check it answers.

The steps, each with its own time limit and a clear error:

1. The port: opened exclusively (the lock pyserial and mpremote take), so a port in use by
   another program is named at once, not after a hang.
2. Maintenance mode. A board running this firmware may have its watchdog armed (a started
   watchdog cannot be stopped, and would reset the board half-way through the copy) and its
   Ctrl-C turned off (0x03 is data while a host talks). So flash first asks the firmware, in
   the protocol, to enter maintenance mode (`maintenance`: motors off, a hard reset into a
   start without the app or the watchdog); a board that does not speak the protocol is reached
   at its REPL with Ctrl-C, and reset into maintenance mode from there. A device that answers
   neither is not a MicroPython board.
3. The checks at the REPL: the MicroPython's .mpy version and architecture (with --mpy).
4. The copy, staged: strut.new/ is written and every file's sha256 checked on the board, then
   its MANIFEST; then one switch renames strut/ to strut.old/ and strut.new/ to strut/. boot.py
   completes or rolls back a switch that a power cut interrupted.
5. The signing key (protocol/SPEC.md 7): the board gets the key this laptop holds for its id,
   or a new one (kept in link/keys.py's store first, never printed), or none (--key none: the
   board takes unsigned commands). It is staged and switched with the firmware.
6. Out of maintenance mode, a hard reset, and get_info must answer with the expected versions.

The firmware ships inside this package (tensegrity_firmware, tensegrity_protocol), so an
installed `tensegrity` can flash a board without a checkout."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from .files import (
    BAUD,
    FlashError,
    board_config,
    compile_mpy,
    expected_version,
    firmware_files,
    mpy_cross_version,
)
from .repl import (
    RESET_NOTE,
    Repl,
    check_mpy,
    enter_maintenance,
    leave_maintenance,
    mpremote,
    open_port,
)

__all__ = [
    "BAUD",
    "KEY_MODES",
    "FlashError",
    "board_config",
    "check_info",
    "compile_mpy",
    "enter_maintenance",
    "expected_version",
    "firmware_files",
    "flash",
    "mpy_cross_version",
    "open_port",
]


def flash(
    port: str,
    board: str | None = None,
    config_file: Path | None = None,
    check: bool = True,
    log: Callable[[str], None] = lambda s: None,
    timeout_s: float = 120.0,
    mpy: bool = False,
    key: str = "auto",
) -> dict[str, object]:
    """Maintenance mode, staged copy, verify, switch, reset, check info; the board's info.

    `key`: "auto" gives the board the key this laptop holds for it, or a new one; "new" a new
    one (the old one is kept beside it as .old); "none" leaves the board without a key."""
    from tensegrity_firmware.strut.boards import BOARDS

    from ..link import keys

    if key not in KEY_MODES:
        raise FlashError(f"key must be one of {', '.join(KEY_MODES)}, got {key!r}")
    cfg = board_config(board, config_file)
    mcu = BOARDS[cfg["board"]]["mcu"]
    with tempfile.TemporaryDirectory() as tmp:
        files = firmware_files()
        if mpy:  # everything that can be checked here is, before the board is touched
            log(f"precompiling with mpy-cross for {mcu}")
            files = compile_mpy(files, str(mcu), Path(tmp))
        ser, repl = enter_maintenance(port, log)
        try:
            if mpy:
                check_mpy(repl, str(mcu))
            board_id = _board_id(repl)
            secret = _choose_key(board_id, key, log)
        except BaseException:
            log("nothing was copied: the board leaves maintenance mode and runs its firmware")
            leave_maintenance(repl)
            raise
        finally:
            ser.close()
        if secret is not None:
            key_file = Path(tmp) / "tensegrity.key"
            fd = os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as f:
                f.write(secret)
        config_path = Path(tmp) / "config.json"
        config_path.write_text(json.dumps(cfg, indent=1) + "\n", encoding="utf-8")
        files.append((config_path, "strut/config.json"))
        # everything under strut/ is staged in strut.new/; boot.py and main.py are staged beside
        staged = [(local, _staged_name(remote)) for local, remote in files]
        if secret is not None:
            staged.append((key_file, "tensegrity.key.new"))
        size = sum(local.stat().st_size for local, _ in files)
        budget = max(30.0, size / (BAUD / 10) * 4)  # four times the wire time, at least 30 s
        script = (
            "import os\n"
            "def rm(p):\n"
            " try:\n  m=os.stat(p)[0]\n except OSError:\n  return\n"
            " if m & 0x4000:\n  for e in os.listdir(p):\n   rm(p+'/'+e)\n  os.rmdir(p)\n"
            " else:\n  os.remove(p)\n"
            "rm('strut.new')\nos.mkdir('strut.new')\n"
        )
        args = ["exec", script]
        for local, remote in staged:
            args += ["+", "fs", "cp", str(local), f":{remote}"]
        log(f"copying {len(files)} files to {port} (staged in strut.new/)")
        mpremote(port, args, min(timeout_s, budget))
        log("verifying sha256 on the board")
        out = mpremote(port, ["fs", "sha256sum", *[f":{r}" for _, r in staged]], 60.0)
        digests = [
            line.strip()
            for line in out.splitlines()
            if len(line.strip()) == 64 and all(c in "0123456789abcdef" for c in line.strip())
        ]
        manifest = {}
        for (local, remote), got in zip(staged, digests, strict=False):
            want = hashlib.sha256(local.read_bytes()).hexdigest()
            if got != want:
                raise FlashError(
                    f"{remote} on the board has sha256 {got}, expected {want}; nothing was "
                    "switched: the board keeps its firmware"
                )
            if not remote.startswith("tensegrity.key"):
                manifest[remote] = want
        if len(digests) != len(staged):
            raise FlashError(f"sha256sum answered for {len(digests)} of {len(staged)} files")
    switch = (
        "import os\n"
        f"f=open('strut.new/MANIFEST','w')\nf.write({json.dumps(json.dumps(manifest))})\n"
        "f.close()\n"
        "def rm(p):\n"
        " try:\n  m=os.stat(p)[0]\n except OSError:\n  return\n"
        " if m & 0x4000:\n  for e in os.listdir(p):\n   rm(p+'/'+e)\n  os.rmdir(p)\n"
        " else:\n  os.remove(p)\n"
        "rm('strut.old')\n"
        "try:\n os.rename('strut','strut.old')\nexcept OSError:\n pass\n"
        "os.rename('strut.new','strut')\n"
        "for n in ('boot.py','main.py'):\n os.rename(n+'.new',n)\n"
        "rm('config.json')\n" + _key_switch(key, secret) + "rm('maintenance')\n"
    )
    log("switching to the new firmware")
    mpremote(port, ["exec", switch], 30.0)
    log("resetting the board")
    try:
        mpremote(
            port, ["exec", RESET_NOTE.format(why="update") + "import machine\nmachine.reset()"], 5.0
        )
    except FlashError:
        pass  # the board drops the connection as it resets
    if key == "new":
        keys.rotate_in(board_id)
    if not check:
        return {}
    if cfg["link"] != "usb":
        log(f"the board talks over {cfg['link']}, not this port: info check skipped")
        return {}
    info = check_info(port, log=log)
    if bool(info.get("signing")) != (secret is not None):
        raise FlashError(
            f"the board says signing is {'on' if info.get('signing') else 'off'}, which is not "
            "what was written"
        )
    return info


KEY_MODES = ("auto", "new", "none")


def _board_id(repl: Repl) -> int:
    """The id the firmware will give in info: machine.unique_id(), little-endian, 64 bits."""
    answer = repl.exec("import machine\nprint(machine.unique_id().hex())").strip()
    try:
        return int.from_bytes(bytes.fromhex(answer), "little") & 0xFFFFFFFFFFFFFFFF
    except ValueError:
        raise FlashError(f"the board did not say its unique id: {answer!r}") from None


def _choose_key(board_id: int, mode: str, log: Callable[[str], None]) -> bytes | None:
    """The key to give the board. A new key is stored on this laptop before it is written to
    the board, so that no board ever holds a key that no laptop has."""
    from ..link import keys

    path = keys.key_path(board_id)
    if mode == "none":
        log("the board gets no key: it will take unsigned commands (protocol 1.0's way)")
        return None
    if mode == "auto":
        try:
            held = keys.load_key(board_id)
        except keys.KeyFileError as e:
            raise FlashError(str(e)) from e
        if held is not None:
            log(f"signing: the board gets this laptop's key for it ({path})")
            return held
    secret = keys.new_key()
    if mode == "new":
        keys.write_key(keys.staged_path(board_id), secret)
        log(f"signing: a new key for the board; the old one is kept as {path}.old")
    else:
        keys.write_key(path, secret)
        log(f"signing: a new key for the board, kept in {path}")
    return secret


def _key_switch(mode: str, secret: bytes | None) -> str:
    """The switch script's lines for the key: they only commit the change (the new key, its
    sha256 checked, renamed to tensegrity.key.next; an empty one for no key), which the
    firmware carries out at its next start, before it reads the key, in steps a power cut
    cannot split (firmware/strut/keyswitch.py, SPEC.md 7)."""
    if secret is None:
        return "rm('tensegrity.key.next')\nopen('tensegrity.key.next','wb').close()\n"
    return "rm('tensegrity.key.next')\nos.rename('tensegrity.key.new','tensegrity.key.next')\n"


def _staged_name(remote: str) -> str:
    if remote.startswith("strut/"):
        return "strut.new/" + remote[len("strut/") :]
    return remote + ".new"


def check_info(
    port: str, timeout_s: float = 10.0, log: Callable[[str], None] = lambda s: None
) -> dict[str, object]:
    """Ask the running firmware for its info; FlashError unless its versions are the expected."""
    from ..link.session import LinkError
    from ..robots.strut import StrutRobot

    deadline = time.monotonic() + timeout_s
    last: Exception | None = None
    while time.monotonic() < deadline:
        try:
            robot = StrutRobot(port, ack_timeout_s=0.2)
        except LinkError as e:
            last = e
            time.sleep(0.2)
            continue
        info = robot.info or {}
        robot.port.close()
        got = (info.get("fw_major"), info.get("fw_minor"), info.get("fw_patch"))
        if got != expected_version():
            raise FlashError(f"the board runs firmware {got}, expected {expected_version()}")
        log(
            f"board {info.get('board')!r} answers: protocol {info.get('protocol')}, "
            f"firmware {'.'.join(map(str, got))}"
        )
        return info
    raise FlashError(
        f"the board at {port} did not answer get_info after the reset: {last}; the previous "
        "firmware is kept in strut.old/ on the board"
    )
