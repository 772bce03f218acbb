"""Numba writers of numbers as the fabrication files store them.

Fixed-point decimal text for the text formats (:func:`format_fixed`) and the float32
records of a binary STL (:func:`stl_records_f32`); the validated interface is
:mod:`anaglyph_caustics.exchange.mesh_io`. ``nogil``, so that writers can run them in
parallel threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .mesh_check import edge_cross

__all__ = [
    "format_fixed",
    "stl_records_f32",
]


#: "00" "01" ... "99": two digits per division by 100.
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode("ascii"),
                       dtype=np.uint8).copy()
#: 10**0 .. 10**19 (uint64).
_POW10 = np.array([10**i for i in range(20)], dtype=np.uint64)


@njit(cache=True)
def _write_number(out, pos, v, decimals, pairs, pow10):
    """Write integer ``v`` at ``out[pos:]`` as a fixed-point decimal; return the end.

    ``decimals`` digits after the point and at least one before it. The length is
    counted first and the digits written from the last one backwards, the integer part
    two at a time (``pairs``: the 200 characters "00" to "99"; ``pow10``: 10**0 to
    10**19).
    """
    if v < 0:
        out[pos] = 45  # '-'
        pos += 1
        v = -v
    u = np.uint64(v)
    nd = 1
    while nd < 20 and u >= pow10[nd]:
        nd += 1
    n_int = nd - decimals if nd > decimals else 1
    end = pos + n_int + (decimals + 1 if decimals > 0 else 0)
    ten = np.uint64(10)
    hundred = np.uint64(100)
    p = end
    for _ in range(decimals):
        p -= 1
        out[p] = np.uint8(48 + u % ten)
        u //= ten
    if decimals > 0:
        p -= 1
        out[p] = 46  # '.'
    while u >= hundred:
        q = u // hundred
        r = 2 * (u - q * hundred)
        p -= 2
        out[p] = pairs[r]
        out[p + 1] = pairs[r + 1]
        u = q
    if u >= ten:
        p -= 2
        out[p] = pairs[2 * u]
        out[p + 1] = pairs[2 * u + 1]
    else:
        p -= 1
        out[p] = np.uint8(48 + u)
    return end


@njit(cache=True, nogil=True)
def format_fixed(values, decimals, literals, literal_start):
    """Text lines ``lit0 v0 lit1 v1 ... v(k-1) litk`` for every row of an integer array.

    A fixed-point formatter: ``values`` holds the numbers times ``10**decimals`` (already
    rounded to integers), and every number is written with exactly ``decimals`` digits
    after the point (``decimals = 0``: plain integers; a leading ``-`` for negative
    numbers, at least one digit before the point). The text of one row is the literal
    pieces and the numbers interleaved.

    Parameters
    ----------
    values : ndarray of shape (N, k), int64
        Absolute values below 2**62.
    decimals : int
        Digits after the decimal point, 0 to 18.
    literals : ndarray of shape (L,), uint8
        The k + 1 literal pieces back to back (ASCII).
    literal_start : ndarray of shape (k + 2,), int64
        Piece ``j`` is ``literals[literal_start[j]:literal_start[j + 1]]``.

    Returns
    -------
    ndarray of shape (B,), uint8
        The text of all rows.
    """
    n, k = values.shape
    lit_total = literal_start[k + 1] - literal_start[0]
    # at most 19 digits, a sign and a point per number
    out = np.empty(n * (lit_total + k * (21 + decimals)), dtype=np.uint8)
    pairs = _PAIRS
    pow10 = _POW10
    pos = 0
    for i in range(n):
        for j in range(k + 1):
            for c in range(literal_start[j], literal_start[j + 1]):
                out[pos] = literals[c]
                pos += 1
            if j < k:
                pos = _write_number(out, pos, values[i, j], decimals, pairs, pow10)
    return out[:pos]


@njit(cache=True, nogil=True)
def stl_records_f32(vertices32, faces):
    """Build the 50-byte records of a binary STL: normal, 3 corners (float32), attribute 0.

    The corners are ``vertices32[faces]``, as stored; the unit normal is computed in
    float64 from them, ``n = (p1 - p0) × (p2 - p0) / |…|`` (zero for a zero-area
    triangle), then rounded to float32. Gathered from the float32 table, half the size
    of a float64 one, without a (3 F, 3) copy of the corners. Little-endian records
    (the machine must be little-endian, as numba targets are).

    Parameters
    ----------
    vertices32 : ndarray of shape (V, 3), float32
        E.g. ``(vertices_m * 1e3).astype(np.float32)``.
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F * 50,), uint8
    """
    nf = faces.shape[0]
    out = np.empty(nf * 50, dtype=np.uint8)
    rec = np.empty(12, dtype=np.float32)
    rec_b = rec.view(np.uint8)
    p = np.empty((3, 3))
    for i in range(nf):
        for j in range(3):
            for k in range(3):
                p[j, k] = np.float64(vertices32[faces[i, j], k])
        nx, ny, nz = edge_cross(p, 0, 1, 2)
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if ln > 0:
            nx /= ln
            ny /= ln
            nz /= ln
        else:
            nx = 0.0
            ny = 0.0
            nz = 0.0
        rec[0] = nx
        rec[1] = ny
        rec[2] = nz
        for j in range(3):
            rec[3 + 3 * j] = p[j, 0]
            rec[4 + 3 * j] = p[j, 1]
            rec[5 + 3 * j] = p[j, 2]
        o = i * 50
        for q in range(48):
            out[o + q] = rec_b[q]
        out[o + 48] = 0  # attribute byte count
        out[o + 49] = 0
    return out
