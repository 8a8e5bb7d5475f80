"""`tensegrity flash`: copy the firmware to a strut board with mpremote, verify, reset, check.

The firmware ships inside this package (tensegrity_firmware, tensegrity_protocol), so an
installed `tensegrity` can flash a board without a checkout.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from . import TensegrityError


class FlashError(TensegrityError):
    """Flashing failed: the step and what went wrong are in the message."""


def firmware_files() -> list[tuple[Path, str]]:
    """(local file, path on the board) for every firmware file."""
    fw = resources.files("tensegrity_firmware")
    files = [(Path(str(fw / "boot.py")), "boot.py"), (Path(str(fw / "main.py")), "main.py")]
    strut = fw / "strut"
    for entry in sorted(strut.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".py") and entry.name != "__init__.py":
            files.append((Path(str(entry)), f"strut/{entry.name}"))
    schema = resources.files("tensegrity_protocol") / "schema.py"
    files.append((Path(str(schema)), "strut/schema.py"))
    return files


#: mpy-cross architecture per board MCU
MARCH = {"esp32": "xtensawin", "esp32s3": "xtensawin", "rp2": "armv6m", "unix": "x64"}


def compile_mpy(files: list[tuple[Path, str]], mcu: str, out_dir: Path) -> list[tuple[Path, str]]:
    """strut/*.py precompiled with mpy-cross for the board's architecture (less RAM at import:
    the board does not compile them). boot.py, main.py and config.json stay as they are."""
    march = MARCH.get(mcu)
    if march is None:
        raise FlashError(f"no mpy-cross architecture for MCU {mcu!r}")
    out: list[tuple[Path, str]] = []
    for local, remote in files:
        if not (remote.startswith("strut/") and remote.endswith(".py")):
            out.append((local, remote))
            continue
        target = out_dir / (Path(remote).stem + ".mpy")
        p = subprocess.run(
            [sys.executable, "-m", "mpy_cross", f"-march={march}", "-o", str(target), str(local)],
            capture_output=True,
            text=True,
        )
        if p.returncode != 0:
            raise FlashError(f"mpy-cross failed on {remote}: {(p.stderr or p.stdout).strip()}")
        out.append((target, remote[:-3] + ".mpy"))
    return out


def board_config(board: str, config_file: Path | None) -> dict[str, object]:
    from tensegrity_firmware.strut.boards import check_config

    cfg: dict[str, object] = {}
    if config_file is not None:
        try:
            cfg = json.loads(Path(config_file).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise FlashError(f"cannot read the board config {config_file}: {e}") from e
        if not isinstance(cfg, dict):
            raise FlashError(f"{config_file} must hold a JSON object")
    if board is not None:
        cfg["board"] = board
    try:
        return check_config(cfg)
    except ValueError as e:
        raise FlashError(f"board config: {e}") from e


def expected_version() -> tuple[int, int, int]:
    from tensegrity_firmware.strut.version import VERSION

    return tuple(VERSION)  # type: ignore[return-value]


def _mpremote(port: str, args: list[str], timeout_s: float) -> str:
    cmd = [sys.executable, "-m", "mpremote", "connect", port, *args]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as e:
        raise FlashError(f"mpremote did not finish within {timeout_s:.0f} s") from e
    if p.returncode != 0:
        raise FlashError(f"mpremote failed ({p.returncode}): {(p.stderr or p.stdout).strip()}")
    return p.stdout


def flash(
    port: str,
    board: str | None = None,
    config_file: Path | None = None,
    check: bool = True,
    log: Callable[[str], None] = lambda s: None,
    timeout_s: float = 120.0,
    mpy: bool = False,
) -> dict[str, object]:
    """Copy, verify by sha256, reset, and check the board's info. Returns the board's info."""
    from tensegrity_firmware.strut.boards import BOARDS

    cfg = board_config(board, config_file)
    files = firmware_files()
    with tempfile.TemporaryDirectory() as tmp:
        if mpy:
            mcu = BOARDS[cfg["board"]]["mcu"]
            log(f"precompiling with mpy-cross for {mcu}")
            files = compile_mpy(files, mcu, Path(tmp))
        # the other form of each module goes, so that the board imports what was just copied
        stale = [
            r[:-4] + ".py" if r.endswith(".mpy") else r[:-3] + ".mpy"
            for _, r in files
            if r.startswith("strut/")
        ]
        config_path = Path(tmp) / "config.json"
        config_path.write_text(json.dumps(cfg, indent=1) + "\n", encoding="utf-8")
        files.append((config_path, "config.json"))
        script = "import os\ntry:\n    os.mkdir('strut')\nexcept OSError:\n    pass\n"
        script += f"for f in {stale!r}:\n    try:\n        os.remove(f)\n    except OSError:\n"
        script += "        pass\n"
        args = ["exec", script]
        for local, remote in files:
            args += ["+", "fs", "cp", str(local), f":{remote}"]
        log(f"copying {len(files)} files to {port}")
        _mpremote(port, args, timeout_s)
        log("verifying sha256")
        out = _mpremote(port, ["fs", "sha256sum", *[f":{r}" for _, r in files]], timeout_s)
        digests = [
            line.strip()
            for line in out.splitlines()
            if len(line.strip()) == 64 and all(c in "0123456789abcdef" for c in line.strip())
        ]
        for (local, remote), got in zip(files, digests, strict=False):
            want = hashlib.sha256(local.read_bytes()).hexdigest()
            if got != want:
                raise FlashError(f"{remote} on the board has sha256 {got}, expected {want}")
        if len(digests) != len(files):
            raise FlashError(f"sha256sum answered for {len(digests)} of {len(files)} files")
    log("resetting the board")
    try:
        _mpremote(port, ["exec", "import machine\nmachine.reset()"], 5.0)
    except FlashError:
        pass  # the board drops the connection as it resets
    if not check:
        return {}
    if cfg["link"] != "usb":
        log(f"the board talks over {cfg['link']}, not this port: info check skipped")
        return {}
    return check_info(port, log=log)


def check_info(
    port: str, timeout_s: float = 10.0, log: Callable[[str], None] = lambda s: None
) -> dict[str, object]:
    """Ask the running firmware for its info; FlashError unless its versions are the expected."""
    from .link.session import LinkError
    from .robots.strut import StrutRobot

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
    raise FlashError(f"the board at {port} did not answer get_info after the reset: {last}")
