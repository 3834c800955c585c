"""daq: drivers, simulators and data acquisition for wireless channel measurement campaigns."""

# The one place the version is written (pyproject.toml reads it from here); a literal, so that
# starting a command does not pay for importlib.metadata.
__version__ = "0.1.0"

__all__ = ["__version__"]
