"""The signing keys of strut boards on this laptop (protocol/SPEC.md 7), one file per board id.

A key is 32 random bytes, kept as 64 hex digits in `<dir>/<board id as 16 hex digits>.key`
with user-only permissions; the directory is $TENSEGRITY_KEYS, else
$XDG_CONFIG_HOME/tensegrity/keys, else ~/.config/tensegrity/keys. `tensegrity flash` makes
and rotates them; every command that talks to a board finds its key here by the id the board
gives in `info`. Nothing here prints a key.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from tensegrity_protocol.schema import KEY_LEN

from .. import TensegrityError


class KeyFileError(TensegrityError):
    """A key file that cannot be used: the message says which and why."""


def keys_dir() -> Path:
    env = os.environ.get("TENSEGRITY_KEYS")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "tensegrity" / "keys"


def key_path(board_id: int) -> Path:
    return keys_dir() / f"{board_id:016x}.key"


def read_key(path: Path) -> bytes:
    """A key file's key; KeyFileError if others may read it or it is not a key."""
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        raise KeyFileError(f"there is no key file {path}") from None
    except OSError as e:
        raise KeyFileError(f"cannot read the key file {path}: {e.strerror or e}") from None
    except UnicodeDecodeError:  # raw bytes: a key copied from the board's file, say
        raise KeyFileError(
            f"{path} does not hold a key: a key file is {2 * KEY_LEN} hex digits on one line "
            f"(text), not raw bytes"
        ) from None
    if os.name == "posix" and mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(
            f"the key file {path} may be read by other users (mode {stat.S_IMODE(mode):o}): "
            f"chmod 600 {path}"
        )
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_LEN:
        raise KeyFileError(f"{path} does not hold a key ({2 * KEY_LEN} hex digits)")
    return key


def load_key(board_id: int) -> bytes | None:
    """The key this laptop holds for the board, or None."""
    path = key_path(board_id)
    if not path.exists():
        return None
    return read_key(path)


def write_key(path: Path, key: bytes) -> None:
    """Write a key file with user-only permissions from its first byte on (no window in which
    another user could read it), replacing any file there at once."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(key.hex() + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def new_key() -> bytes:
    return secrets.token_bytes(KEY_LEN)


def staged_path(board_id: int) -> Path:
    """Where a rotated key waits until the board holds it."""
    return key_path(board_id).with_suffix(".key.new")


def rotate_in(board_id: int) -> None:
    """The staged key becomes the board's key; the previous one is kept as .key.old."""
    path, staged = key_path(board_id), staged_path(board_id)
    if path.exists():
        os.replace(path, path.with_name(path.name + ".old"))
    os.replace(staged, path)
