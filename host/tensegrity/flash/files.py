"""What `tensegrity flash` copies: the firmware's files, precompiled with mpy-cross where asked,
the board's config, and the versions the board must answer with."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

from .. import TensegrityError

BAUD = 115200


class FlashError(TensegrityError):
    """Flashing failed: the step and what went wrong are in the message."""


def firmware_files() -> list[tuple[Path, str]]:
    """(local file, path on the board) for every firmware file."""
    fw = resources.files("tensegrity_firmware")
    files = [
        (Path(str(fw / "boot.py")), "boot.py"),
        (Path(str(fw / "main.py")), "main.py"),
    ]
    strut = fw / "strut"
    for entry in sorted(strut.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".py") and entry.name != "__init__.py":
            files.append((Path(str(entry)), f"strut/{entry.name}"))
    for name in ("schema.py", "fingerprint.py"):
        files.append((Path(str(resources.files("tensegrity_protocol") / name)), f"strut/{name}"))
    return files


#: mpy-cross architecture per board MCU, and its number in sys.implementation._mpy
MARCH = {"esp32": "xtensawin", "esp32s3": "xtensawin", "rp2": "armv6m", "unix": "x64"}


MPY_ARCH = {"x64": 2, "armv6m": 4, "armv7emsp": 7, "xtensawin": 10}


def compile_mpy(
    files: list[tuple[Path, str]], mcu: str, out_dir: Path, march: str | None = None
) -> list[tuple[Path, str]]:
    """strut/*.py precompiled with mpy-cross for the board's architecture (less RAM at import:
    the board does not compile them). boot.py, main.py and config.json stay as they are.
    `march` names mpy-cross's architecture where the MCU's is not the one (an x86 build)."""
    march = march or MARCH.get(mcu)
    if march is None:
        raise FlashError(f"no mpy-cross architecture for MCU {mcu!r}")
    out: list[tuple[Path, str]] = []
    for local, remote in files:
        if not (remote.startswith("strut/") and remote.endswith(".py")):
            out.append((local, remote))
            continue
        target = out_dir / (Path(remote).stem + ".mpy")
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "mpy_cross",
                f"-march={march}",
                "-o",
                str(target),
                str(local),
            ],
            capture_output=True,
        )
        if p.returncode != 0:
            text = (p.stderr or p.stdout).decode("utf-8", "replace").strip()
            raise FlashError(f"mpy-cross failed on {remote}: {text}")
        out.append((target, remote[:-3] + ".mpy"))
    return out


def mpy_cross_version() -> tuple[int, int]:
    """The (version, sub-version) of the .mpy files mpy-cross writes with native code (the
    firmware's viper and native functions): byte 2 of the header holds arch << 2 | sub."""
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "probe.py"
        src.write_text("import micropython\n\n\n@micropython.native\ndef f():\n    pass\n")
        out = Path(tmp) / "probe.mpy"
        p = subprocess.run(
            [sys.executable, "-m", "mpy_cross", "-march=x64", "-o", str(out), str(src)],
            capture_output=True,
        )
        if p.returncode != 0:
            raise FlashError("mpy-cross does not run: pip install mpy-cross")
        header = out.read_bytes()[:4]
    return header[1], header[2] & 3


def board_config(board: str | None, config_file: Path | None) -> dict[str, object]:
    from tensegrity_firmware.strut.boards import check_config

    cfg: dict[str, object] = {}
    if config_file is not None:
        try:
            cfg = json.loads(Path(config_file).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FlashError(f"there is no board config {config_file}") from None
        except OSError as e:
            raise FlashError(f"cannot read the board config {config_file}: {e.strerror}") from None
        except ValueError as e:
            raise FlashError(f"the board config {config_file} is not JSON: {e}") from None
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
