"""Binning of the traced photons: landing lines, screen images and label moments.

Parallel kernels that are race-free and independent of the thread count (each bin is
summed by one task, in photon order). They read what :func:`.photon.trace_batch` wrote.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .photon import STATUS_DIRECT, STATUS_GHOST

__all__ = ["landing_lines", "deposit", "screen_moments"]


@njit(parallel=True, cache=True, nogil=True)
def landing_lines(pos, dirn, wl_k, status, lab_row, lab_col, weight, chunks,
                  out_line, out_k, out_lab_row, out_lab_col, out_w, tally, tally_w):
    """Compact the photons that reach the screens into their landing lines.

    A photon that leaves its last surface at ``p`` with direction ``d`` (``d_z < 0``)
    lands on the screen plane ``z = z_s`` at ``x = A_x + z_s B_x``, ``y = A_y + z_s B_y``
    with ``A = p_xy − p_z d_xy / d_z`` (where it crosses z = 0) and ``B = d_xy / d_z``:
    four numbers give its landing point on every screen.

    Parameters
    ----------
    pos, dirn : ndarray of shape (N, 3)
    wl_k, status, lab_row, lab_col, weight : ndarray of shape (N,)
        As written by :func:`trace_batch`.
    chunks : int
        Number of parallel chunks (the result does not depend on it).
    out_line : ndarray of shape (N, 4)
        ``(A_x, A_y, B_x, B_y)`` (m, m, 1, 1) of each photon kept, in photon order.
    out_k, out_lab_row, out_lab_col, out_w : ndarray of shape (N,)
        Its wavelength index, label and weight; the label row is -1 unless the photon is
        direct and labelled.
    tally : ndarray of shape (5,), int64
        Photons of each fate (``STATUS_*``) among the N, added in place.
    tally_w : ndarray of shape (5,), float64
        Their summed weights, added in place.

    Returns
    -------
    int
        The number of photons kept (to the screens and going down), first in the outputs.
    """
    n = pos.shape[0]
    counts = np.zeros(chunks + 1, dtype=np.int64)
    fates = np.zeros((chunks, 5), dtype=np.int64)
    fates_w = np.zeros((chunks, 5))
    for c in prange(chunks):
        i0 = (n * c) // chunks
        i1 = (n * (c + 1)) // chunks
        m = 0
        for i in range(i0, i1):
            stt = status[i]
            fates[c, stt] += 1
            fates_w[c, stt] += weight[i]
            if stt <= STATUS_GHOST and dirn[i, 2] < 0.0:
                m += 1
        counts[c + 1] = m
    for c in range(chunks):
        counts[c + 1] += counts[c]
        for f in range(5):
            tally[f] += fates[c, f]
            tally_w[f] += fates_w[c, f]
    for c in prange(chunks):
        i0 = (n * c) // chunks
        i1 = (n * (c + 1)) // chunks
        j = counts[c]
        for i in range(i0, i1):
            stt = status[i]
            dzi = dirn[i, 2]
            if stt > STATUS_GHOST or not dzi < 0.0:
                continue
            bx = dirn[i, 0] / dzi
            by = dirn[i, 1] / dzi
            pz = pos[i, 2]
            out_line[j, 0] = pos[i, 0] - pz * bx
            out_line[j, 1] = pos[i, 1] - pz * by
            out_line[j, 2] = bx
            out_line[j, 3] = by
            out_k[j] = wl_k[i]
            out_w[j] = weight[i]
            if stt == STATUS_DIRECT and lab_row[i] >= 0:
                out_lab_row[j] = lab_row[i]
                out_lab_col[j] = lab_col[i]
            else:
                out_lab_row[j] = -1
                out_lab_col[j] = -1
            j += 1
    return counts[chunks]


@njit(parallel=True, cache=True, nogil=True)
def deposit(line, wl_k, lab_row, lab_col, line_w, count, screen_z, x0, y1, inv_bx, inv_by,
            chan_e, label_e, groups, stripes, images, line_moments):
    """Accumulate landing photons on every screen and in the label moments.

    Race-free and independent of the thread count: in the first pass each parallel task
    owns a group of screens and a stripe of grid rows, in the second a stripe of label
    rows; each reads every photon once, so each bin is summed by one task, in photon
    order.

    Parameters
    ----------
    line : ndarray of shape (N, 4)
        ``(A_x, A_y, B_x, B_y)`` of each photon (:func:`landing_lines`); only the first
        ``count`` are read.
    wl_k, lab_row, lab_col : ndarray of shape (N,)
        Wavelength index and label (image row, column; row -1 if none).
    line_w : ndarray of shape (N,)
        Photon weights: a photon adds ``line_w · chan_e`` (and ``line_w · label_e``).
    count : int
        Number of photons.
    screen_z : ndarray of shape (S,)
        Heights of the screen planes, metres.
    x0, y1 : float
        Left and top edge of the screen grid, metres (grid row 0 is at the top, y = y1).
    inv_bx, inv_by : float
        Inverse bin width and height, 1/m.
    chan_e : ndarray of shape (L, C)
        Energy a photon of each wavelength adds to each channel, W: the energy per photon
        times the channel weight (``energy · channels.T``, one contiguous row per
        wavelength).
    label_e : ndarray of shape (L, 3)
        Likewise for the label moments' weights (``energy · label_w.T``), W.
    groups : int
        Number of screen groups (1 ≤ groups ≤ S).
    stripes : int
        Number of grid-row stripes (image tasks = groups × stripes; label tasks = stripes
        × groups too).
    images : ndarray of shape (S, Hs, Ws, C)
        Accumulated in place.
    line_moments : ndarray of shape (H, W, 3, 8)
        Per label and weight w: ``Σw, Σw·A_x, Σw·A_y, Σw·B_x, Σw·B_y, Σw·A_x², Σw·A_x·B_x,
        Σw·B_x²`` of direct photons, accumulated in place; :func:`screen_moments` turns
        them into the moments on each screen.
    """
    n_s = screen_z.size
    hs = images.shape[1]
    ws = images.shape[2]
    nc = images.shape[3]
    hl = line_moments.shape[0]
    n_tasks = groups * stripes
    for task in prange(n_tasks):
        grp = task // stripes
        q = task % stripes
        s0 = (n_s * grp) // groups
        s1 = (n_s * (grp + 1)) // groups
        g0 = (hs * q) // stripes
        g1 = (hs * (q + 1)) // stripes
        for i in range(count):
            ax = line[i, 0]
            ay = line[i, 1]
            bx = line[i, 2]
            by = line[i, 3]
            k = wl_k[i]
            pw = line_w[i]
            for s in range(s0, s1):
                zs = screen_z[s]
                fr = (y1 - (ay + zs * by)) * inv_by
                if fr >= g0 and fr < g1:
                    fc = (ax + zs * bx - x0) * inv_bx
                    if fc >= 0.0 and fc < ws:
                        gi = int(fr)
                        gj = int(fc)
                        for c in range(nc):
                            images[s, gi, gj, c] += pw * chan_e[k, c]
    for task in prange(n_tasks):
        l0 = (hl * task) // n_tasks
        l1 = (hl * (task + 1)) // n_tasks
        for i in range(count):
            lr = lab_row[i]
            if lr < l0 or lr >= l1:
                continue
            lc = lab_col[i]
            k = wl_k[i]
            ax = line[i, 0]
            ay = line[i, 1]
            bx = line[i, 2]
            by = line[i, 3]
            pw = line_w[i]
            for w in range(3):
                e = pw * label_e[k, w]
                ex = e * ax
                line_moments[lr, lc, w, 0] += e
                line_moments[lr, lc, w, 1] += ex
                line_moments[lr, lc, w, 2] += e * ay
                line_moments[lr, lc, w, 3] += e * bx
                line_moments[lr, lc, w, 4] += e * by
                line_moments[lr, lc, w, 5] += ex * ax
                line_moments[lr, lc, w, 6] += ex * bx
                line_moments[lr, lc, w, 7] += e * bx * bx


@njit(parallel=True, cache=True, nogil=True)
def screen_moments(line_moments, screen_z, out):
    """Label moments on each screen from the screen-independent line moments.

    With ``x = A_x + z_s B_x`` and ``y = A_y + z_s B_y`` on the screen at height z_s::

        Σw·x  = Σw·A_x + z_s Σw·B_x
        Σw·y  = Σw·A_y + z_s Σw·B_y
        Σw·x² = Σw·A_x² + 2 z_s Σw·A_x·B_x + z_s² Σw·B_x²

    Parameters
    ----------
    line_moments : ndarray of shape (H, W, 3, 8)
        As accumulated by :func:`deposit`.
    screen_z : ndarray of shape (S,)
    out : ndarray of shape (S, H, W, 3, 4)
        ``[Σw, Σw·x, Σw·y, Σw·x²]`` per screen, label and weight, written.
    """
    h = line_moments.shape[0]
    w = line_moments.shape[1]
    n_s = screen_z.size
    for r in prange(h):
        for s in range(n_s):
            z = screen_z[s]
            zz = z * z
            z2 = 2.0 * z
            for c in range(w):
                for k in range(3):
                    out[s, r, c, k, 0] = line_moments[r, c, k, 0]
                    out[s, r, c, k, 1] = line_moments[r, c, k, 1] + z * line_moments[r, c, k, 3]
                    out[s, r, c, k, 2] = line_moments[r, c, k, 2] + z * line_moments[r, c, k, 4]
                    out[s, r, c, k, 3] = (line_moments[r, c, k, 5] + z2 * line_moments[r, c, k, 6]
                                          + zz * line_moments[r, c, k, 7])
