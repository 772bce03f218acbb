"""Numba writers of numbers as the fabrication files store them.

Fixed-point decimal text for the text formats (:func:`format_fixed`) and the float32
records of a binary STL (:func:`stl_records`); the validated interface is
:mod:`anaglyph_caustics.exchange.mesh_io`. ``nogil``, so that writers can run them in
parallel threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "format_fixed",
    "stl_records",
    "stl_records_scaled",
]


@njit(cache=True)
def _write_number(out, pos, v, decimals, tmp):
    """Write integer ``v`` at ``out[pos:]`` as a fixed-point decimal; return the end.

    ``decimals`` digits after the point; ``tmp`` is scratch of at least 40 bytes.
    """
    if v < 0:
        out[pos] = 45  # '-'
        pos += 1
        v = -v
    # digits from the last one backwards into tmp (unsigned: cheap division by 10)
    u = np.uint64(v)
    ten = np.uint64(10)
    n = 0
    for _ in range(decimals):
        tmp[n] = np.uint8(48 + u % ten)
        u //= ten
        n += 1
    if decimals > 0:
        tmp[n] = 46  # '.'
        n += 1
    while True:
        tmp[n] = np.uint8(48 + u % ten)
        u //= ten
        n += 1
        if u == 0:
            break
    for q in range(n):
        out[pos + q] = tmp[n - 1 - q]
    return pos + n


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
    tmp = np.empty(64, dtype=np.uint8)
    pos = 0
    for i in range(n):
        for j in range(k + 1):
            for c in range(literal_start[j], literal_start[j + 1]):
                out[pos] = literals[c]
                pos += 1
            if j < k:
                pos = _write_number(out, pos, values[i, j], decimals, tmp)
    return out[:pos]


@njit(cache=True, nogil=True)
def stl_records(vertices, faces):
    """Build the 50-byte records of a binary STL: normal, 3 corners (float32), attribute 0.

    The unit normal is computed in float64 from the corners,
    ``n = (p1 - p0) × (p2 - p0) / |…|`` (zero for a zero-area triangle), then rounded to
    float32 like the corners.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F * 50,), uint8
        Little-endian records (the machine must be little-endian, as numba targets are).
    """
    nf = faces.shape[0]
    out = np.zeros(nf * 50, dtype=np.uint8)
    rec = np.empty(12, dtype=np.float32)
    rec_b = rec.view(np.uint8)
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        ux = vertices[b, 0] - vertices[a, 0]
        uy = vertices[b, 1] - vertices[a, 1]
        uz = vertices[b, 2] - vertices[a, 2]
        vx = vertices[c, 0] - vertices[a, 0]
        vy = vertices[c, 1] - vertices[a, 1]
        vz = vertices[c, 2] - vertices[a, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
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
            p = faces[i, j]
            rec[3 + 3 * j] = vertices[p, 0]
            rec[4 + 3 * j] = vertices[p, 1]
            rec[5 + 3 * j] = vertices[p, 2]
        o = i * 50
        for q in range(48):
            out[o + q] = rec_b[q]
    return out


@njit(cache=True, nogil=True)
def stl_records_scaled(vertices, faces, scale):
    """:func:`stl_records` of the corners ``vertices * scale`` as float32 stores them.

    The same bytes as ``stl_records(c, arange(3 F).reshape(F, 3))`` with
    ``c = (vertices[faces] * scale).astype(np.float32).astype(np.float64)``: every
    corner is scaled and rounded to float32 where it is read, and the normal computed
    from the rounded corners, without the (3 F, 3) copies.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
        E.g. metres.
    faces : ndarray of shape (F, 3), int64
    scale : float
        E.g. 1e3 (metres to millimetres).

    Returns
    -------
    ndarray of shape (F * 50,), uint8
    """
    nf = faces.shape[0]
    out = np.zeros(nf * 50, dtype=np.uint8)
    rec = np.empty(12, dtype=np.float32)
    rec_b = rec.view(np.uint8)
    p = np.empty((3, 3))
    for i in range(nf):
        for j in range(3):
            for k in range(3):
                p[j, k] = np.float64(np.float32(vertices[faces[i, j], k] * scale))
        ux = p[1, 0] - p[0, 0]
        uy = p[1, 1] - p[0, 1]
        uz = p[1, 2] - p[0, 2]
        vx = p[2, 0] - p[0, 0]
        vy = p[2, 1] - p[0, 1]
        vz = p[2, 2] - p[0, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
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
    return out
