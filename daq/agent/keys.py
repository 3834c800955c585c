"""MAVLink 2 signing keys: a 32-byte secret stored as 64 hex characters in a private file."""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from daq.errors import ConfigError

KEY_BYTES = 32


class KeyFileError(ConfigError, PermissionError):
    """The key file is missing, malformed or readable by other users."""


def generate_key_file(path: str | Path, *, overwrite: bool = False) -> Path:
    """Write a new random key to `path` with mode 0600 and return the path.

    Refuses to replace an existing file unless `overwrite` is set.
    """
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path} exists; refusing to overwrite a key (pass --force)") from None
    with os.fdopen(fd, "w") as handle:
        os.fchmod(handle.fileno(), 0o600)
        handle.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path


def load_key_file(path: str | Path) -> bytes:
    """Read a 32-byte key from `path`; the file must not be readable by group or others."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise KeyFileError(f"key file {path} does not exist (create one with `daq agent keygen --out {path}`)") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(
            f"key file {path} is accessible by other users (mode {stat.S_IMODE(mode):04o}); "
            f"run `chmod 600 {path}`"
        )
    text = path.read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f"key file {path} must hold {2 * KEY_BYTES} hex characters") from None
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"key file {path} holds {len(key)} bytes, expected {KEY_BYTES}")
    return key
