"""Numba kernels that turn lens row outlines into the tracer's tables.

Called by :func:`anaglyph_caustics.simulation.tracer.prepare_geometry`, which validates
the input and documents the tables; see :mod:`anaglyph_caustics._kernels.hits` and
:mod:`anaglyph_caustics._kernels.photon` for how the tracer uses them. Rows own disjoint
ranges of segments and of bins, so every kernel here runs over rows (or blocks) in
parallel without races, and fills each row's lists in segment order: the results do not
depend on the number of threads.
"""

from __future__ import annotations

import math

from numba import njit, prange

__all__ = ["outline_segments", "count_bins", "row_tables", "zero_fill"]

#: Error codes of :func:`outline_segments`, per row (0: valid).
OUTLINE_NOT_FINITE = 1
OUTLINE_NOT_CCW = 2
OUTLINE_REPEATED_VERTEX = 3


@njit(parallel=True, cache=True, nogil=True)
def outline_segments(verts, kind_in, pix_in, starts, top_kind,
                     seg4, kind, pix, prev, nxt, seg_len, nx, nz, extent, area, n_top, err):
    """Segments of every row outline, each row started at its flat top.

    Parameters
    ----------
    verts : ndarray of shape (M, 2)
        All rows' vertices (x, z), m, row r at ``starts[r]:starts[r + 1]``,
        counter-clockwise; segment i of a row goes from vertex i to vertex i + 1.
    kind_in, pix_in : ndarray of shape (M,)
        Kind and pixel label of each segment.
    starts : ndarray of shape (R + 1,)
    top_kind : int
        The kind of a flat-top segment. A row with exactly one is rotated so that its
        top is the row's segment 0 (the same polygon, its labels carried along).
    seg4, kind, pix, prev, nxt : ndarray, outputs
        ``seg4[s] = (a_x, a_z, e_x, e_z)`` (start point, edge vector), kind and label,
        indices of the previous and next segment of the same row.
    seg_len, nx, nz : ndarray of shape (M,), outputs
        Length |e| (m) and outward unit normal ``(e_z, −e_x)/|e|`` of each segment (0 and
        NaN for a zero-length one, which ``err`` reports).
    extent : ndarray of shape (R, 4), output
        x_min, x_max, z_min, z_max of each row.
    area : ndarray of shape (R,), output
        Signed area (shoelace; > 0 counter-clockwise), m².
    n_top : ndarray of shape (R,), output
        Number of flat-top segments of each row.
    err : ndarray of shape (R,), output
        0, or the first of ``OUTLINE_NOT_FINITE``, ``OUTLINE_NOT_CCW``,
        ``OUTLINE_REPEATED_VERTEX`` that applies.
    """
    n_rows = starts.size - 1
    for r in prange(n_rows):
        s0 = starts[r]
        n = starts[r + 1] - s0
        finite = True
        tops = 0
        rot = 0
        for i in range(n):
            if not (math.isfinite(verts[s0 + i, 0]) and math.isfinite(verts[s0 + i, 1])):
                finite = False
            if kind_in[s0 + i] == top_kind:
                if tops == 0:
                    rot = i
                tops += 1
        if tops != 1:
            rot = 0
        n_top[r] = tops
        repeated = False
        a2 = 0.0
        xmin = math.inf
        xmax = -math.inf
        zmin = math.inf
        zmax = -math.inf
        for i in range(n):
            j = s0 + (i + rot) % n
            j1 = s0 + (i + rot + 1) % n
            ax = verts[j, 0]
            az = verts[j, 1]
            ex = verts[j1, 0] - ax
            ez = verts[j1, 1] - az
            if ex == 0.0 and ez == 0.0:
                repeated = True
            s = s0 + i
            seg4[s, 0] = ax
            seg4[s, 1] = az
            seg4[s, 2] = ex
            seg4[s, 3] = ez
            ln = math.sqrt(ex * ex + ez * ez)
            seg_len[s] = ln
            nx[s] = ez / ln if ln > 0.0 else math.nan
            nz[s] = -ex / ln if ln > 0.0 else math.nan
            kind[s] = kind_in[j]
            pix[s] = pix_in[j]
            prev[s] = s0 + (i - 1) % n
            nxt[s] = s0 + (i + 1) % n
            a2 += ax * ez - az * ex
            xmin = min(xmin, ax)
            xmax = max(xmax, ax)
            zmin = min(zmin, az)
            zmax = max(zmax, az)
        extent[r, 0] = xmin
        extent[r, 1] = xmax
        extent[r, 2] = zmin
        extent[r, 3] = zmax
        area[r] = 0.5 * a2
        if not finite:
            err[r] = OUTLINE_NOT_FINITE
        elif not a2 > 0.0:
            err[r] = OUTLINE_NOT_CCW
        elif repeated:
            err[r] = OUTLINE_REPEATED_VERTEX
        else:
            err[r] = 0


@njit(cache=True, inline="always")
def _bin_range(seg4, s, x0, bw, nb):
    """First and last x-bin that segment ``s`` overlaps (1e-9 bin widths of slack)."""
    xa = seg4[s, 0]
    xb = xa + seg4[s, 2]
    lo_x = min(xa, xb)
    hi_x = max(xa, xb)
    lo = int(math.floor((lo_x - x0) / bw - 1e-9))
    hi = int(math.floor((hi_x - x0) / bw + 1e-9))
    lo = min(max(lo, 0), nb - 1)
    hi = min(max(hi, 0), nb - 1)
    return lo, hi


@njit(parallel=True, cache=True, nogil=True)
def count_bins(seg4, starts, row_top_seg, row_x0, row_bw, row_nb, row_cell0, counts, row_hf):
    """How many segments each x-bin lists, and which rows are height fields.

    A row's full-width flat top (``row_top_seg[r] >= 0``) is left out of the lists (the
    tracer intersects it in closed form). ``row_hf[r]``: that top is the row's first
    segment and every other segment has e_x >= 0 (the rest of the outline goes left
    to right, so the glass below the top is z_b(x) <= z <= z_top).
    """
    for r in prange(starts.size - 1):
        x0 = row_x0[r]
        bw = row_bw[r]
        nb = row_nb[r]
        c0 = row_cell0[r]
        top = row_top_seg[r]
        hf = top == starts[r]
        for s in range(starts[r], starts[r + 1]):
            if s == top:
                continue
            if seg4[s, 2] < 0.0:
                hf = False
            lo, hi = _bin_range(seg4, s, x0, bw, nb)
            for b in range(lo, hi + 1):
                counts[c0 + b] += 1
        row_hf[r] = hf


@njit(parallel=True, cache=True, nogil=True)
def row_tables(seg4, kind, starts, row_top_seg, row_hf, row_x0, row_bw, row_nb, row_cell0,
               cell_ptr, block, tooth_kind, cell_seg, hf_first, blk_z, seg_tooth):
    """Fill the tables that follow from the bins' counts and the height-field rows.

    The four tables come from one kernel: numba loads each cached kernel on its own
    (index, object code, linking), a few milliseconds each, on its first call in a process.

    * ``cell_seg``: the CSR lists ``cell_seg[cell_ptr[c]:cell_ptr[c + 1]]`` of the
      segments overlapping each x-bin, in segment order (a row's full-width flat top,
      ``row_top_seg[r]``, left out, as by :func:`count_bins`).
    * ``hf_first``: per x-bin of a height-field row (``row_hf[r]``), the first chain
      segment reaching the bin: the first k of the chain (segments ``starts[r] + 1 ...``)
      whose right end, as a running maximum, is at or beyond the bin's left edge
      ``x0 + b·bw`` (at most the chain's last segment). Other rows' bins are left as
      they are.
    * ``blk_z[b] = (z_min, z_max)`` over segments ``block·b ... block·(b + 1) − 1``.
    * ``seg_tooth``: the flanks of the zigzag teeth of height-field rows. In a row's
      chain (segments ``starts[r] + 1 ... starts[r + 1] − 1``), a segment of kind
      ``tooth_kind`` going down to the right followed by one going up to the right (a V,
      glass above it) are each other's partner: ``seg_tooth[d] = d + 1`` and
      ``seg_tooth[d + 1] = d``. Every other entry is set to −1.
    """
    n_rows = starts.size - 1
    pos = cell_ptr[:-1].copy()
    for r in prange(n_rows):
        x0 = row_x0[r]
        bw = row_bw[r]
        nb = row_nb[r]
        c0 = row_cell0[r]
        top = row_top_seg[r]
        for s in range(starts[r], starts[r + 1]):
            if s == top:
                continue
            lo, hi = _bin_range(seg4, s, x0, bw, nb)
            for b in range(lo, hi + 1):
                c = c0 + b
                cell_seg[pos[c]] = s
                pos[c] += 1
    for r in prange(n_rows):
        if not row_hf[r]:
            continue
        k0 = starts[r] + 1
        k1 = starts[r + 1]
        k = k0
        acc = seg4[k, 0] + seg4[k, 2]
        for b in range(row_nb[r]):
            edge = row_x0[r] + b * row_bw[r]
            while k < k1 and acc < edge:
                k += 1
                if k < k1:
                    acc = max(acc, seg4[k, 0] + seg4[k, 2])
            hf_first[row_cell0[r] + b] = min(k, k1 - 1)
    m = seg4.shape[0]
    for b in prange(blk_z.shape[0]):
        lo_z = math.inf
        hi_z = -math.inf
        for s in range(b * block, min(m, (b + 1) * block)):
            za = seg4[s, 1]
            zb = za + seg4[s, 3]
            lo_z = min(lo_z, min(za, zb))
            hi_z = max(hi_z, max(za, zb))
        blk_z[b, 0] = lo_z
        blk_z[b, 1] = hi_z
    for r in prange(n_rows):
        for s in range(starts[r], starts[r + 1]):
            seg_tooth[s] = -1
        if not row_hf[r]:
            continue
        s = starts[r] + 1
        while s < starts[r + 1] - 1:
            if (kind[s] == tooth_kind and kind[s + 1] == tooth_kind
                    and seg4[s, 2] > 0.0 and seg4[s, 3] < 0.0
                    and seg4[s + 1, 2] > 0.0 and seg4[s + 1, 3] > 0.0):
                seg_tooth[s] = s + 1
                seg_tooth[s + 1] = s
                s += 2
            else:
                s += 1


@njit(parallel=True, cache=True, nogil=True)
def zero_fill(flat):
    """Set a 1-D float array to zero, in 16 consecutive parts shared by the threads.

    Each part is written front to back, so the pages of fresh memory are first touched in
    order; measured on the project's 2-core VM, 240 MiB take 0.06–0.07 s this way against
    0.10–0.11 s for ``ndarray.fill`` in one thread.
    """
    n = flat.size
    for part in prange(16):
        for i in range(part * n // 16, (part + 1) * n // 16):
            flat[i] = 0.0
