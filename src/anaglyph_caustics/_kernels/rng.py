"""Random numbers of the photon tracer: counter-based streams and table sampling.

A counter-based generator: photon ``i`` of a run with seed ``S`` has the stream
``splitmix64(h(S, i) + k·γ)``, ``k = 1, 2, ...``, so results do not depend on the number
of threads or on the batch size. Discrete distributions given as a cumulative table (the
emission cells' areas, the solar spectrum) are sampled by inverse CDF through a guide
table (:func:`make_guide`, :func:`_guided_search`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["photon_stream", "make_guide"]

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def _next(state):
    """Advance a splitmix64 state; return (new state, uniform float in [0, 1))."""
    state = state + _GAMMA
    return state, float(_mix(state) >> _S11) * _INV53


@njit(cache=True)
def photon_stream(seed, index):
    """Return the initial random state of photon ``index`` for ``seed`` (both >= 0)."""
    return _mix(_mix(np.uint64(seed) ^ _M2) + np.uint64(index) * _GAMMA)


@njit(cache=True, inline="always")
def _search_right(cdf, v):
    """First index i with cdf[i] > v (numpy's searchsorted, side="right")."""
    lo = 0
    hi = cdf.size
    while lo < hi:
        m = (lo + hi) >> 1
        if cdf[m] <= v:
            lo = m + 1
        else:
            hi = m
    return lo


@njit(cache=True, inline="always")
def _guided_search(cdf, guide, v, scale):
    """``_search_right(cdf, v)`` for 0 ≤ v < cdf[-1] via a guide table (Chen 1974).

    ``guide[g]`` is the answer for ``v = g·cdf[-1]/G``; the answer for v in bucket g is
    at least that, so a short forward scan finds the same index as the binary search.
    ``scale = G / cdf[-1]`` is given by the caller (computed once per run, no division
    here); the guide's margin (see :func:`make_guide`) covers the rounding of ``v·scale``.
    """
    g = int(v * scale)
    if g >= guide.size:
        g = guide.size - 1
    j = guide[g]
    n = cdf.size
    while j < n - 1 and cdf[j] <= v:
        j += 1
    return j


def make_guide(cdf, size=None):
    """Guide table for :func:`_guided_search` (``size`` defaults to 4·len(cdf))."""
    cdf = np.asarray(cdf, dtype=np.float64)
    size = int(size or 4 * cdf.size)
    # a hair (1e-12 relative) below each bucket's start: the kernel's rounding of
    # v/cdf[-1]·size may put a v just below a start into that bucket, and the guide must
    # not point past the answer (the scan only moves forward)
    v = np.arange(size) * (cdf[-1] / size) * (1.0 - 1e-12)
    return np.minimum(np.searchsorted(cdf, v, side="right"), cdf.size - 1).astype(np.int64)
