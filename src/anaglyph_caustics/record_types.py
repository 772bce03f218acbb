"""Typed shapes of the dicts the package returns and records.

The records are plain dicts, because they are written as JSON (``lens.json``, ``run.json``,
``metrics.json``, ``sweep.json``) and read back by other tools; these ``TypedDict`` classes
name their keys and value types for readers and for mypy, and change nothing on disk.
"""

from __future__ import annotations

from typing import TypedDict

__all__ = ["ErrorSummary"]


class ErrorSummary(TypedDict):
    """Mean, 95th percentile and maximum of an error map over its counted pixels.

    The statistics are in the error's own unit (a fraction for e_i and e_d, metres for
    lengths); ``None`` or NaN when ``count`` is 0.
    """

    mean: float | None
    p95: float | None
    max: float | None
    count: int
