"""daq: drivers, simulators and data acquisition for wireless channel measurement campaigns."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("daq")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.1.0"

__all__ = ["__version__"]
