"""Parser for `/proc/net/wireless` (sans-IO).

Kernel layout (`net/wireless/wext-proc.c`): two header lines, then one row per device,
`"%6s: %04x  %3d%c  %3d%c  %3d%c  %6d %6d %6d %6d %6d   %6d"`: name, status (hex), link,
level, noise (each followed by `.` when updated since the last read), nwid, crypt, frag,
retry, misc, missed beacons. With cfg80211 `level` is dBm and `link` = clamp(level, −110, −40)
+ 110; noise −256 means invalid. A zeroed row means "no current BSS".
"""

from __future__ import annotations

from dataclasses import dataclass, field

from daq.errors import DataError


class ProcWirelessError(DataError, ValueError):
    """A row of /proc/net/wireless that does not have the kernel's layout."""


@dataclass(frozen=True)
class ProcWirelessRow:
    """One interface row; levels in dBm (on cfg80211 drivers), None when invalid."""

    iface: str
    status: int
    link: int
    level_dbm: int
    noise_dbm: int | None
    updated: tuple[bool, bool, bool]  # link, level, noise carried the `.` marker
    nwid: int
    crypt: int
    frag: int
    retry: int
    misc: int
    missed_beacon: int
    raw: str
    warnings: tuple[str, ...] = field(default=())

    @property
    def no_bss(self) -> bool:
        return self.link == 0 and self.level_dbm == 0 and (self.noise_dbm or 0) == 0


def _quality(token: str, what: str, lineno: int) -> tuple[int, bool]:
    updated = token.endswith(".")
    try:
        return int(token.rstrip(".")), updated
    except ValueError:
        raise ProcWirelessError(f"/proc/net/wireless line {lineno}: bad {what} value {token!r}") from None


def parse_proc_net_wireless(text: str) -> list[ProcWirelessRow]:
    """All device rows; the two header lines are skipped whatever their width."""
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if lineno <= 2 or not line.strip():
            continue
        if ":" not in line:
            raise ProcWirelessError(f"/proc/net/wireless line {lineno}: no `iface:` in {line!r}")
        name, rest = line.split(":", 1)
        tokens = rest.split()
        if len(tokens) != 10:
            raise ProcWirelessError(
                f"/proc/net/wireless line {lineno}: expected 10 values after {name.strip()}:, "
                f"got {len(tokens)} in {line!r}"
            )
        try:
            status = int(tokens[0], 16)
            counters = [int(t) for t in tokens[4:]]
        except ValueError:
            raise ProcWirelessError(f"/proc/net/wireless line {lineno}: bad number in {line!r}") from None
        link, u1 = _quality(tokens[1], "link", lineno)
        level, u2 = _quality(tokens[2], "level", lineno)
        noise, u3 = _quality(tokens[3], "noise", lineno)
        warnings = []
        if level < 0:
            expected = min(max(level, -110), -40) + 110
            if link != expected:
                warnings.append(f"link {link} != clamp(level, -110, -40) + 110 = {expected}")
        row = ProcWirelessRow(
            iface=name.strip(), status=status, link=link, level_dbm=level,
            noise_dbm=None if noise == -256 else noise, updated=(u1, u2, u3),
            nwid=counters[0], crypt=counters[1], frag=counters[2], retry=counters[3],
            misc=counters[4], missed_beacon=counters[5], raw=line, warnings=tuple(warnings),
        )
        if row.no_bss:
            row = ProcWirelessRow(**{**row.__dict__, "warnings": row.warnings + ("no BSS",)})
        rows.append(row)
    return rows
