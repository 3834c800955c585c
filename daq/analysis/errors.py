"""The one exception analysis raises when a fit cannot be made from the data it was given."""

from __future__ import annotations

from daq.errors import DataError


class AnalysisError(DataError, ValueError):
    """A fit could not be made; the message says which fit and why (too few samples, ...)."""
