"""Summary statistics of error maps, shared by the lens record, the report and the metrics.

One function, :func:`abs_summary`, so that every place that prints or records "mean, 95th
percentile and maximum of |e|" counts the same pixels the same way.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .record_types import ErrorSummary

__all__ = ["abs_summary", "summary"]


def summary(values: npt.ArrayLike, mask: npt.ArrayLike | None = None, *, absolute: bool = False,
            empty: float | None = float("nan")) -> ErrorSummary:
    """Mean, 95th percentile, maximum and count of ``values`` over ``mask``.

    Parameters
    ----------
    values : array_like
        Any shape; non-finite entries are not counted.
    mask : array_like of bool, optional
        Same shape as ``values``; only its true entries are counted (default all).
    absolute : bool
        Summarise ``|values|`` instead of ``values``.
    empty : float or None
        The value of the three statistics when nothing is counted (default NaN; the lens
        record writes ``None``, i.e. JSON null).

    Returns
    -------
    ErrorSummary
        ``{"mean", "p95", "max", "count"}``; the three statistics are ``empty`` when
        nothing is counted (``count == 0``).

    Examples
    --------
    >>> s = summary([1.0, -3.0, float("nan"), 2.0], absolute=True)
    >>> s["mean"], s["max"], s["count"]
    (2.0, 3.0, 3)
    """
    a = np.asarray(values, dtype=float)
    if absolute:
        a = np.abs(a)
    sel = np.isfinite(a)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    v = a[sel]
    if v.size == 0:
        return {"mean": empty, "p95": empty, "max": empty, "count": 0}
    return {
        "mean": float(v.mean()),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
        "count": int(v.size),
    }


def abs_summary(values: npt.ArrayLike, mask: npt.ArrayLike | None = None, *,
                empty: float | None = float("nan")) -> ErrorSummary:
    """:func:`summary` of ``|values|``: the error statistics of the lens record and report.

    Examples
    --------
    >>> abs_summary([0.1, -0.2], mask=[True, False])["max"]
    0.1
    """
    return summary(values, mask, absolute=True, empty=empty)
