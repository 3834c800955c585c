"""One root for the package's exceptions, in three families the command line maps to exit codes.

Every error class of `daq` derives from one family and keeps its builtin base (`ValueError`,
`OSError`, ...), so `except DaqError` catches anything the package raises on purpose while
existing `except ValueError` code keeps working.

- `ConfigError`: a file or setting the user gave is wrong (campaign, floor plan, calibration).
- `DeviceError`: a device, link, simulator or cluster did not do what was asked.
- `DataError`: bytes, documents or tables that do not decode or do not fit an analysis.
"""

from __future__ import annotations

__all__ = ["ConfigError", "DaqError", "DataError", "DeviceError", "exit_code_of"]


class DaqError(Exception):
    """Root of every exception the package raises on purpose."""


class ConfigError(DaqError):
    """A file or setting given by the user is invalid; the message names where."""


class DeviceError(DaqError):
    """A device, link, simulator or cluster failed or did not answer."""


class DataError(DaqError):
    """Data that does not decode, validate or fit."""


EXIT_CODES: dict[type[DaqError], int] = {ConfigError: 2, DeviceError: 1, DataError: 1}
"""Exit codes of the command line per family (2: like a usage error, the input must change)."""


def exit_code_of(error: BaseException) -> int:
    """The command-line exit code for an error (1 for anything not of a known family)."""
    for family, code in EXIT_CODES.items():
        if isinstance(error, family):
            return code
    return 1
