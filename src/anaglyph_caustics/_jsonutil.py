"""Conversion of run records and metrics to JSON-ready values."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj, *, max_array_size=None):
    """JSON-ready copy of ``obj``, recursively.

    Dicts (keys as strings), lists and tuples are copied; numpy scalars become Python
    numbers; NaN and infinities become ``None``; arrays become lists, or, when
    ``max_array_size`` is given and they are larger, the string ``"array of shape …"``;
    objects with a ``to_dict()`` are converted through it; anything else becomes ``str``.
    """
    def conv(x):
        if isinstance(x, dict):
            return {str(k): conv(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [conv(v) for v in x]
        if isinstance(x, np.ndarray):
            if max_array_size is not None and x.size > max_array_size:
                return f"array of shape {x.shape}"
            return conv(x.tolist())
        if isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float):
            return x if math.isfinite(x) else None
        if isinstance(x, (str, int, bool)) or x is None:
            return x
        if hasattr(x, "to_dict"):
            return conv(x.to_dict())
        return str(x)

    return conv(obj)
