"""Turn a designed lens into row outlines (paper §3 Figs. 5-6; §4, Algorithm A1 lines 11-13).

:func:`build_geometry` takes the relaxed prisms of a
:class:`~anaglyph_caustics.design_types.LensDesign` (facet x-interval, pixel served) and
produces, for every image row, one simple counter-clockwise polygon in the x-z plane:

* the bottom carries the prisms, each planar or subdivided into planar pieces
  (single-/double-curved, Fig. 5), whose angles are solved for their real heights so that
  their light lands on their pixel (Eqs. 1-5 applied to each piece);
* the prisms' heights follow the alignment of Fig. 10;
* empty stretches are filled with a 45° zigzag (line 13) that returns light upwards by
  two total internal reflections;
* a flat top at ``z_top`` = highest point of the whole lens's bottom + ``min_thickness``,
  and vertical sides at the common x extent of all rows.
"""

from __future__ import annotations

import math

import numpy as np

from .._kernels import geometry as _kg
from .._stats import summary
from ..design_types import LensDesign
from ..errors import InputError
from ..geometry_types import (
    SEG_FACET,
    SEG_OTHER,
    SEG_SIDE,
    SEG_TOP,
    SEG_VERTICAL,
    SEG_ZIGZAG,
    SEGMENT_KIND_NAMES,
    LensGeometry,
    RowProfile,
)
from ..relaxation import ACCEPTED_OVERLAP_TOLERANCE
from .parameters import GeometryParameters

__all__ = ["build_geometry", "ALIGNMENT_TOLERANCE"]

#: Gaps up to this (m) between neighbouring facets are closed (the facets touch).
GAP_TOLERANCE = 1e-12
#: Vertical steps up to this (m) are closed (the prisms join continuously).
Z_SNAP = 1e-12
#: Convergence of the heights in alignments (b) and (c), metres.
ALIGNMENT_TOLERANCE = 1e-13
_MAX_ALIGNMENT_ITERATIONS = 60
#: Rounds of raising fins and re-solving the prisms (``GeometryParameters.min_wall``).
_MAX_FIN_ITERATIONS = 8


def _fin_raise(rows, xl, xr, b_start, bz, z_low, min_wall, z_snap):
    """How far to raise each prism so that no long thin fin hangs down (metres).

    A prism narrower than ``min_wall`` whose neighbours on both sides end higher than its
    own ends hangs down between two vertical steps; if the lower step is taller than the
    prism is wide, it is a long thin structure, and the prism is raised by that step.
    """
    n_p = xl.size
    out = np.zeros(n_p)
    first = b_start[:-1]
    last = b_start[1:] - 1
    same_l = np.zeros(n_p, bool)
    same_l[1:] = rows[1:] == rows[:-1]
    same_r = np.zeros(n_p, bool)
    same_r[:-1] = rows[:-1] == rows[1:]
    inner = same_l & same_r
    idx = np.nonzero(inner & ((xr - xl) < min_wall))[0]
    if idx.size == 0:
        return out
    step_l = bz[last[idx - 1]] - bz[first[idx]]
    step_r = bz[first[idx + 1]] - bz[last[idx]]
    step = np.minimum(step_l, step_r)
    fin = (step_l > z_snap) & (step_r > z_snap) & (step > (xr - xl)[idx])
    out[idx[fin]] = step[fin]
    return out


def _merge_short_segments(vx, vz, vk, vp, v_start, tol):
    """Remove every outline segment shorter than ``tol`` (m) by dropping its end vertex.

    The short segment and the one after it become one segment, which takes the kind and
    pixel of the one after it (the longer one, whose direction it keeps to within
    ``tol``). A row's first vertex and its top's two vertices are never dropped.
    """
    keep = np.ones(vx.size, bool)
    for r in range(v_start.size - 1):
        a, b = int(v_start[r]), int(v_start[r + 1])
        last = a
        for i in range(a + 1, b - 2):
            if math.hypot(vx[i] - vx[last], vz[i] - vz[last]) < tol:
                keep[i] = False
                vk[last], vp[last] = vk[i], vp[i]
            else:
                last = i
    counts = np.add.reduceat(keep.astype(np.int64), v_start[:-1]) if vx.size else []
    out_start = np.zeros_like(v_start)
    np.cumsum(counts, out=out_start[1:])
    return vx[keep], vz[keep], vk[keep], vp[keep], out_start


def _validate(design):
    if not isinstance(design, LensDesign):
        raise InputError(
            f"build_geometry needs a LensDesign, got {type(design).__name__}; "
            "run design.design first"
        )
    h, w = design.shape
    for name in ("alpha", "prism_x", "prism_width", "active", "designed_disparity"):
        a = np.asarray(getattr(design, name))
        if a.shape != (h, w):
            raise InputError(
                f"design field {name} has shape {a.shape}, expected {(h, w)}; rebuild the design"
            )
    if np.asarray(design.pixel_x).shape != (w,) or np.asarray(design.pixel_y).shape != (h,):
        raise InputError("design pixel_x/pixel_y do not match the image shape; rebuild the design")
    if not design.n_red > math.sqrt(2.0):
        raise InputError(
            f"refractive index {design.n_red:.4f} at λ_red is not above √2 ≈ 1.4142, so the 45° "
            "zigzag fill cannot block light by total internal reflection; choose a denser material"
        )


def _prisms(design, gap_tolerance=GAP_TOLERANCE):
    """Active prisms sorted by (row, x), with facet intervals made non-overlapping.

    Gaps up to ``gap_tolerance`` (m) are closed: the facets touch.
    """
    active = np.asarray(design.active, bool) & (np.asarray(design.prism_width) > 0)
    rows, cols = np.nonzero(active)
    x = np.asarray(design.prism_x, float)[rows, cols]
    w = np.asarray(design.prism_width, float)[rows, cols]
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(w))):
        raise InputError("an active prism has a non-finite position or width; rebuild the design")
    xl = x - 0.5 * w
    xr = x + 0.5 * w
    order = np.lexsort((xl, rows))
    rows, cols, xl, xr = rows[order], cols[order], xl[order], xr[order]
    same = rows[1:] == rows[:-1]
    overlap = xr[:-1] - xl[1:]
    bad = same & (overlap > ACCEPTED_OVERLAP_TOLERANCE)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise InputError(
            f"prisms of pixels ({rows[i]}, {cols[i]}) and ({rows[i + 1]}, {cols[i + 1]}) "
            f"overlap by "
            f"{overlap[i] * 1e6:.3f} µm; relax the design until no prisms overlap"
        )
    touch = same & (overlap > -gap_tolerance)
    xl[1:][touch] = xr[:-1][touch]
    if np.any(xr <= xl):
        raise InputError(
            "a prism became narrower than 1 pm after removing overlaps; relax the design"
        )
    return rows, cols, xl, xr


def _pieces(xl, xr, params):
    if params.profile == "planar":
        return np.ones(xl.size, np.int64)
    w = xr - xl
    if params.min_feature > 0:
        fit = np.floor(w / params.min_feature * (1 + 1e-12)).astype(np.int64)
    else:
        fit = np.full(xl.size, params.subdivisions, np.int64)
    return np.clip(fit, 1, params.subdivisions).astype(np.int64)


class _Solved:
    """Piece boundaries and per-piece optics of every prism for given lowest heights."""

    def __init__(self, xl, xr, px, disp, k, b_start, z_low, mode, n_c, n_r, a_max, guess,
                 previous=None):
        nb = int(b_start[-1])
        npc = nb - xl.size
        self.bx = np.empty(nb)
        self.bz = np.empty(nb)
        self.alpha = np.empty(npc) if previous is None else previous.alpha.copy()
        self.land = np.empty(npc)
        self.disp = np.empty(npc)
        self.zc = np.empty(npc)
        _kg.solve_prisms(xl, xr, px, disp, k, z_low, b_start, mode, n_c, n_r, a_max, guess,
                         previous is not None, self.bx, self.bz, self.alpha, self.land,
                         self.disp, self.zc)


def build_geometry(design: LensDesign, params: GeometryParameters | None = None) -> LensGeometry:
    """Row outlines of a designed lens (Algorithm A1 lines 11-13, Figs. 5, 6, 10).

    Parameters
    ----------
    design : LensDesign
        The relaxed design: per pixel ``(H, W)`` the facet centre ``prism_x`` (m), width
        ``prism_width`` (m) and ``active``; ``pixel_x`` (W,), ``pixel_y`` (H,) (m); the
        refractive indices; ``designed_disparity`` (H, W) (m) for the error reports.
        The facet intervals of a row must not overlap.
    params : GeometryParameters, optional
        Profile, alignment, fill and fabrication limits (defaults if omitted).

    Returns
    -------
    LensGeometry
        One :class:`RowProfile` per image row (rows without prisms are a zigzag-filled
        block), all with the same x extent and flat top ``z_top``; ``parameters`` is
        ``params.to_dict()``; ``reports`` holds the measured properties (see
        ``docs/geometry.md``): ``subdivision_disparity_error`` and
        ``alignment_disparity_change`` (mean, max as fractions of the target disparity
        range), ``disparity_error`` (total), ``focusing_error_m``, ``lens_width_m``,
        ``lens_depth_m``, ``lens_thickness_m``, ``x_range_m``, ``smallest_segment_m``,
        ``short_segments``, ``pixel_facet_x_range`` (H, W, 2) in metres (NaN where no
        prism), ``pixel_subdivision_error`` and ``pixel_disparity_error`` (H, W) (the
        per-pixel values behind the two statistics; NaN where no prism), and ``facets``:
        per facet segment (in outline order) its row, segment index, pixel column,
        landing x of the mean centre ray (m) and disparity (m).

    Raises
    ------
    InputError
        If the design is malformed, prisms overlap, or the material cannot block light
        with the 45° fill (n_red ≤ √2).
    """
    if params is None:
        params = GeometryParameters()
    if not isinstance(params, GeometryParameters):
        raise InputError(f"params must be GeometryParameters, got {type(params).__name__}")
    _validate(design)
    h_img, w_img = design.shape
    setup = design.params.setup
    z_h = float(setup.screen_distance)
    row_h = float(setup.pixel_height)
    n_c, n_r = float(design.n_cyan), float(design.n_red)
    # the pieces may need slightly more than the design's largest angle at their real
    # height; allow anything below the critical angle of λ_cyan (reported).
    a_max = math.asin(1.0 / n_c) * (1.0 - 1e-9)
    mode = _kg.MODE_LEAST_SQUARES if params.profile == "double-curved" else _kg.MODE_SHIFT

    seg_tol = float(params.segment_tolerance)
    z_snap = max(Z_SNAP, seg_tol)
    rows, cols, xl, xr = _prisms(design, max(GAP_TOLERANCE, seg_tol))
    n_p = xl.size
    px = design.aim_x[rows, cols]  # the pixel centres, or a refinement's aims
    d_design = np.asarray(design.designed_disparity, float)[rows, cols]
    d_for_ls = np.nan_to_num(d_design)
    k = _pieces(xl, xr, params)
    b_start = np.zeros(n_p + 1, np.int64)
    np.cumsum(k + 1, out=b_start[1:])
    row_start = np.searchsorted(rows, np.arange(h_img + 1)).astype(np.int64)

    z_low = np.full(n_p, z_h)
    guess = np.abs(np.asarray(design.alpha, float)[rows, cols])
    guess = np.where(np.isfinite(guess), guess, 0.5 * a_max)
    at_zh = _Solved(xl, xr, px, d_for_ls, k, b_start, z_low, mode, n_c, n_r, a_max, guess)
    sol = at_zh
    iterations = 0
    fins = 0
    if params.min_wall > 0 and params.alignment == "common-height" and n_p:
        for _ in range(_MAX_FIN_ITERATIONS):
            raise_by = _fin_raise(rows, xl, xr, b_start, sol.bz, z_low, params.min_wall, z_snap)
            if not np.any(raise_by > 0):
                break
            fins += int(np.count_nonzero(raise_by > 0))
            z_low = z_low + raise_by
            sol = _Solved(xl, xr, px, d_for_ls, k, b_start, z_low, mode, n_c, n_r, a_max, guess,
                          previous=sol)
    # group of every prism: one per prism in (a); joined groups in (b) and (c)
    group_key = np.arange(n_p, dtype=np.int64)
    if params.alignment != "common-height" and n_p:
        threshold = math.inf if params.alignment == "thick" else params.thickness_threshold
        has_gap = np.zeros(n_p, bool)
        same = rows[1:] == rows[:-1]
        has_gap[1:] = same & (xl[1:] > xr[:-1])
        group = np.zeros(n_p, np.int64)
        first = b_start[:-1]
        last = b_start[1:] - 1
        pfirst = first - np.arange(n_p)
        for it in range(_MAX_ALIGNMENT_ITERATIONS):
            rise_l = sol.bz[first] - z_low
            rise_r = sol.bz[last] - z_low
            s_left = np.where(sol.alpha[pfirst] >= 0, 1.0, -1.0)
            s_right = np.where(sol.alpha[pfirst + k - 1] >= 0, 1.0, -1.0)
            new = np.empty(n_p)
            _kg.chain_levels(row_start, rise_l, rise_r, s_left, s_right, has_gap,
                             float(threshold), z_h, it == 0, group, new)
            change = float(np.max(np.abs(new - z_low)))
            z_low = new
            sol = _Solved(xl, xr, px, d_for_ls, k, b_start, z_low, mode, n_c, n_r, a_max, guess,
                          previous=sol)
            iterations = it + 1
            if change <= ALIGNMENT_TOLERANCE:
                break
        # a key unique over the whole lens: (row, group within the row)
        group_key = rows.astype(np.int64) * (n_p + 1) + group

    # common x extent of all rows
    if n_p:
        x0 = float(xl.min()) - params.end_margin
        x1 = float(xr.max()) + params.end_margin
    else:
        px_all = np.asarray(design.pixel_x, float)
        x0 = float(px_all.min()) - 0.5 * setup.pixel_size - params.end_margin
        x1 = float(px_all.max()) + 0.5 * setup.pixel_size + params.end_margin

    # outline emission (z_top is set once the highest bottom point is known)
    n_teeth_bound = int(math.ceil((x1 - x0) / min(params.zigzag_tooth, 1e300))) + 4
    cap = h_img * (2 * n_teeth_bound + 8) + 4 * int(b_start[-1]) + 16
    from ..limits import check_memory

    check_memory(f"the row outlines of a lens {x1 - x0:.3g} m wide", 21.0 * cap,
                 "lower the screen distance or the pixel size, or widen the zigzag tooth")
    vx, vz, vk, vp = _kg.empty_buffers(cap)
    v_start = np.zeros(h_img + 1, np.int64)
    n_v = _kg.emit_rows(row_start, sol.bx, sol.bz, b_start, k, cols.astype(np.int64), x0, x1,
                        z_h, 0.0, params.zigzag_tooth,
                        max(params.min_feature, params.min_tooth), z_snap,
                        SEG_TOP, SEG_FACET, SEG_VERTICAL, SEG_ZIGZAG, SEG_SIDE, SEG_OTHER,
                        vx, vz, vk, vp, v_start)
    vx, vz, vk, vp = vx[:n_v], vz[:n_v], vk[:n_v], vp[:n_v]
    if seg_tol > 0:
        vx, vz, vk, vp, v_start = _merge_short_segments(vx, vz, vk, vp, v_start, seg_tol)
        n_v = vx.size
    is_top = np.zeros(n_v, bool)
    is_top[v_start[1:] - 1] = True
    is_top[v_start[1:] - 2] = True
    z_bottom_max = float(vz[~is_top].max())
    z_bottom_min = float(vz[~is_top].min())
    z_top = z_bottom_max + params.min_thickness
    vz[is_top] = z_top

    # segment lengths (closing each row)
    nxt = np.arange(1, n_v + 1)
    nxt[v_start[1:] - 1] = v_start[:-1]
    seg_len = np.hypot(vx[nxt] - vx, vz[nxt] - vz)

    pixel_y = np.asarray(design.pixel_y, float)
    verts = np.column_stack([vx, vz])
    profiles = tuple(
        RowProfile(
            row=r,
            vertices=verts[v_start[r]:v_start[r + 1]].copy(),
            segment_kind=vk[v_start[r]:v_start[r + 1]].copy(),
            segment_pixel=vp[v_start[r]:v_start[r + 1]].copy(),
            y_min=float(pixel_y[r] - 0.5 * row_h),
            y_max=float(pixel_y[r] + 0.5 * row_h),
        )
        for r in range(h_img)
    )

    reports = _reports(design, params, rows, cols, xl, xr, k, b_start, at_zh, sol, vk, v_start,
                       seg_len, x0, x1, z_top, z_bottom_min, row_h, a_max, iterations)
    reports.update(_group_report(group_key, b_start, sol.bz))
    reports["thin_fins_removed"] = fins
    return LensGeometry(rows=profiles, z_top=float(z_top), parameters=params.to_dict(),
                        reports=reports)


def _group_report(group_key, b_start, bz):
    """Count the continuously joined groups of prisms and their height spans (Fig. 10)."""
    if group_key.size == 0:
        return {"groups": 0, "group_span_m": {"mean": None, "max": None}}
    owner = np.repeat(np.arange(group_key.size), np.diff(b_start))
    _, gid = np.unique(group_key, return_inverse=True)
    gb = gid[owner]
    n_g = int(gid.max()) + 1
    hi = np.full(n_g, -np.inf)
    lo = np.full(n_g, np.inf)
    np.maximum.at(hi, gb, bz)
    np.minimum.at(lo, gb, bz)
    return {"groups": n_g, "group_span_m": _stat(hi - lo)}


def _stat(a):
    s = summary(a, empty=None)
    return {"mean": s["mean"], "max": s["max"]}


def _per_prism_max(values, k, n_p):
    """Max over each prism's pieces of a per-piece array."""
    if n_p == 0:
        return np.empty(0)
    starts = np.zeros(n_p, np.int64)
    np.cumsum(k[:-1], out=starts[1:])
    return np.maximum.reduceat(values, starts)


def _reports(design, params, rows, cols, xl, xr, k, b_start, at_zh, sol, vk, v_start, seg_len,
             x0, x1, z_top, z_bottom_min, row_h, a_max, iterations):
    h_img, w_img = design.shape
    n_p = xl.size
    prism_of_piece = np.repeat(np.arange(n_p), k)
    d_design = np.asarray(design.designed_disparity, float)[rows, cols]
    target = np.asarray(design.target_disparity, float)[np.asarray(design.active, bool)]
    target = target[np.isfinite(target)]
    d_range = float(target.max() - target.min()) if target.size else 0.0
    scale = d_range if d_range > 0 else math.nan
    px = design.aim_x[rows, cols]  # the pixel centres, or a refinement's aims

    def rel_err(solved):
        e = np.abs(solved.disp - d_design[prism_of_piece]) / scale
        return _per_prism_max(e, k, n_p)

    sub_err = rel_err(at_zh)
    tot_err = rel_err(sol)
    align_change = _per_prism_max(np.abs(sol.disp - at_zh.disp) / scale, k, n_p)
    pp = prism_of_piece
    x_red = sol.land - 0.5 * sol.disp
    x_cyan = sol.land + 0.5 * sol.disp
    # RMS of the red and cyan centre rays' landing errors (what double-curved minimises)
    focus = np.sqrt(0.5 * ((x_red - (px[pp] - 0.5 * d_design[pp])) ** 2
                           + (x_cyan - (px[pp] + 0.5 * d_design[pp])) ** 2))
    focus_px = _per_prism_max(focus, k, n_p)
    landing = _per_prism_max(np.abs(sol.land - px[pp]), k, n_p)

    pix_err = np.full((h_img, w_img), np.nan)
    pix_err[rows, cols] = tot_err
    pix_sub = np.full((h_img, w_img), np.nan)
    pix_sub[rows, cols] = sub_err
    xrange = np.full((h_img, w_img, 2), np.nan)
    xrange[rows, cols, 0] = xl
    xrange[rows, cols, 1] = xr

    # facet segments are emitted in the order of the pieces
    facet_idx = np.nonzero(vk == SEG_FACET)[0]
    seg_row = np.searchsorted(v_start, facet_idx, side="right") - 1
    seg_index = facet_idx - v_start[seg_row]
    assert facet_idx.size == pp.size
    is_short = seg_len < params.min_feature
    short = int(np.count_nonzero(is_short))
    short_by_kind = {name: int(np.count_nonzero(is_short & (vk == code)))
                     for code, name in SEGMENT_KIND_NAMES.items()}
    clamped = int(np.count_nonzero(np.abs(sol.alpha) >= a_max * (1 - 1e-12)))
    return {
        "disparity_range_m": d_range,
        "subdivision_disparity_error": _stat(sub_err),
        "alignment_disparity_change": _stat(align_change),
        "disparity_error": _stat(tot_err),
        "focusing_error_m": _stat(focus_px),
        "landing_error_m": _stat(landing),
        "max_abs_alpha_rad": float(np.max(np.abs(sol.alpha))) if n_p else 0.0,
        "pieces_at_angle_limit": clamped,
        "alignment_iterations": int(iterations),
        "prisms": int(n_p),
        "pieces": int(pp.size),
        "lens_width_m": float(x1 - x0),
        "lens_depth_m": float(h_img * row_h),
        "lens_thickness_m": float(z_top - z_bottom_min),
        "x_range_m": [float(x0), float(x1)],
        "bottom_z_range_m": [float(z_bottom_min), float(z_top - params.min_thickness)],
        "smallest_segment_m": float(seg_len.min()),
        "short_segments": short,
        "short_segments_by_kind": short_by_kind,
        "narrow_prisms": int(np.count_nonzero((xr - xl) < params.min_feature)),
        "zigzag_segments": int(np.count_nonzero(vk == SEG_ZIGZAG)),
        "flat_segments": int(np.count_nonzero(vk == SEG_OTHER)),
        "flat_width_m": float(seg_len[vk == SEG_OTHER].sum()),
        "vertical_segments": int(np.count_nonzero(vk == SEG_VERTICAL)),
        "pixel_facet_x_range": xrange,
        "pixel_subdivision_error": pix_sub,
        "pixel_disparity_error": pix_err,
        "facets": {
            "row": seg_row.astype(np.int64),
            "segment": seg_index.astype(np.int64),
            "pixel_column": cols[pp].astype(np.int64),
            "landing_x": sol.land.copy(),
            "disparity": sol.disp.copy(),
        },
    }
