"""The wire-log text format: one chunk per line, `<t_seconds> <C2R|R2C> <hex bytes>`.

`t_seconds` counts from the first chunk, with 3 decimals; C2R is host -> device (written),
R2C device -> host (read). Hex bytes are lowercase pairs separated by single spaces.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from daq.errors import DataError

C2R = "C2R"
R2C = "R2C"


class WireLogError(DataError, ValueError):
    """A wire log line could not be parsed; the message names the file and line."""


@dataclass(frozen=True)
class WireChunk:
    """One chunk of a wire log: time since the first chunk (s), direction, bytes."""

    t_s: float
    direction: str
    data: bytes


def format_chunk(t_s: float, direction: str, data: bytes) -> str:
    """One wire-log line (without newline)."""
    if direction not in (C2R, R2C):
        raise ValueError(f"direction must be {C2R} or {R2C}, got {direction!r}")
    return f"{t_s:.3f} {direction} {data.hex(' ')}"


def parse_line(line: str, *, where: str = "<line>") -> WireChunk | None:
    """Parse one line; None for blank lines and `#` comments."""
    text = line.strip()
    if not text or text.startswith("#"):
        return None
    parts = text.split(None, 2)
    if len(parts) < 3:
        raise WireLogError(f"{where}: expected '<t_seconds> <C2R|R2C> <hex bytes>', got {text[:60]!r}")
    t_text, direction, hex_text = parts
    try:
        t_s = float(t_text)
    except ValueError:
        raise WireLogError(f"{where}: bad time {t_text!r}") from None
    if direction not in (C2R, R2C):
        raise WireLogError(f"{where}: direction must be C2R or R2C, got {direction!r}")
    try:
        data = bytes.fromhex(hex_text)
    except ValueError as exc:
        raise WireLogError(f"{where}: bad hex bytes ({exc})") from None
    return WireChunk(t_s, direction, data)


def read_wire_log(path: str | Path) -> list[WireChunk]:
    """All chunks of a wire log file, in file order; errors name the file and line number."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="ascii").splitlines()
    except FileNotFoundError:
        raise WireLogError(f"wire log {p} does not exist") from None
    except UnicodeDecodeError as exc:
        raise WireLogError(f"wire log {p} is not a text wire log: {exc}") from None
    chunks = []
    for number, line in enumerate(lines, start=1):
        chunk = parse_line(line, where=f"{p}:{number}")
        if chunk is not None:
            chunks.append(chunk)
    return chunks
