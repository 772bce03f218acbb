"""A design that a fabrication process can make (paper §5, Fig. 11).

:func:`constrain` turns a relaxed :class:`~anaglyph_caustics.design_types.LensDesign` into
one whose prisms the process of a :class:`~anaglyph_caustics.process.FabricationProcess`
can cut, in the design stage itself, before the geometry is built:

1. **No lit facet narrower than the smallest feature** (§5: "small prisms can be avoided
   by merging several neighboring dark pixels with a similar depth value to a single
   brighter pixel"). A prism narrower than ``min_feature`` is a pixel too dark for the
   process at its place. Within a row, runs of such pixels whose disparities agree within
   ``merge_tolerance · max|D|`` are merged: their light is summed and given to the pixel
   at the run's intensity-weighted centre, which keeps its own disparity. A run whose
   light is too little for one facet of the smallest width is dithered: 1-D error
   diffusion along the row, with the output levels 0 and ``I_min`` (the intensity whose
   facet is ``min_feature`` wide at that place), so a row's light is kept on average.
   The targets change, so the design (initialisation and relaxation, Algorithm A1) runs
   again; relaxation can squeeze a prism below the limit again, so this repeats a few
   times, and a prism still too narrow after that is removed (its light is reported).
2. **Room for the tool at concave corners** (§5: "For a 2D fabrication process with a
   tool radius that is significant with respect to the smallest lens width, some prisms
   have to be moved apart by the required amount … This triggers the application of the
   relaxation scheme for a second time"; Fig. 11 (c) in the text's numbering). With the
   prisms' lowest points at z_h (Fig. 10a) every prism's high end stands above its
   neighbour, joined to it by a vertical step. Where the neighbour is lower (or not
   clearly higher: within the tool radius), the corner
   at the top of that step is concave: a tool of radius r rounds it with a fillet whose
   tangent length along the facet is ``r / tan((90° − |α|)/2)`` (the corner's opening
   angle is 90° − |α|), 2.1 r at |α| = 40°, which would eat the top of the facet. A gap
   next to the high end moves the step away from the facet: the fill between prisms
   starts at the facet's top (``geometry.build``), so the facet's top becomes a convex
   corner, which the tool does not round, and the gap's own corners are rounded inside
   the gap. The gap needed is ``r (1 + tan(|α|/2))``: in a gap narrower than four tool
   radii the fill is flat at the facet's top (``GeometryParameters.min_tooth``), and the
   flat must hold the fillet of the step's 90° corner (tangent length r) and the fillet
   of the facet's obtuse corner with the flat (tangent length ``r tan(|α|/2)``). The
   relaxation runs a second time with these gaps as required clearances; it works in a
   frame where every prism and its pixel are shifted left by the clearances
   of the pairs to its left, in which "no overlap" is "clearance kept", while every
   prism's offset ``x_pix − x``, and so its angle (Eq. 5), is unchanged. It moves rather
   than shrinks: its error balance is at least :data:`CLEARANCE_BALANCE`.
3. Long thin structures (Fig. 11 (d) in the text's numbering) are a matter of the
   outline and are removed by the geometry stage (``GeometryParameters.min_wall``).

The errors that the constraints cost are reported against the design before them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._kernels import relax as _kr
from .design import disparity_error_reference
from .design_types import LensDesign
from .errors import InputError
from .process import FabricationProcess

__all__ = ["process_grid", "resample_to_grid", "constrain", "tool_clearance", "CLEARANCE_BALANCE",
           "clearance_shortfall", "MERGE_TOLERANCE", "MAX_PASSES"]

#: Disparities of a merged run may differ by at most this fraction of max|D| (§5 speaks of
#: "a similar depth value"; the same tolerance as ``postprocess.merge_disparity_tolerance``).
MERGE_TOLERANCE = 0.05
#: Rounds of merging and relaxing before prisms still too narrow are removed.
MAX_PASSES = 6
#: Smallest ω^l of the second relaxation (module notes, step 2): its overlaps are the
#: tool's clearances, a fraction of a millimetre, and moving the prisms by that costs less
#: (mean |e_d| 0.39 % of max|D| on the planes example under the laser preset) than
#: shrinking them costs light (intensity correlation with the target 0.886 at ω^l = 0.9,
#: 0.912 at 0.97).
CLEARANCE_BALANCE = 0.97
#: Relative slack of the clearance checks (rounding of the relaxation).
_SLACK = 1e-9
#: Merged or dithered pixels get this much more light than the smallest facet needs.
_EMIT_MARGIN = 1e-3
#: Fractional part of the golden ratio: the rows' dithering phases.
_GOLDEN = 0.6180339887498949


# ------------------------------------------------------------------------ the pixel grid


def process_grid(shape, process: FabricationProcess, *, caustic_width: float, columns=None):
    """Rows and columns of the caustic that a process allows, and their pitch.

    The paper keeps the row height h_p constant "to ease fabrication" and varies only the
    widths: with a sheet process the row height is the sheet thickness; a printer's is a
    whole number of layers closest to the pixel width; otherwise pixels are square.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)`` of the input image.
    process : FabricationProcess
    caustic_width : float
        Width of the caustic on the wall, metres.
    columns : int, optional
        Pixel columns (default: the image's W).

    Returns
    -------
    rows, columns : int
    pixel_size, row_height : float
        Metres.
    """
    h, w = (int(v) for v in shape)
    if not (isinstance(caustic_width, (int, float)) and math.isfinite(caustic_width)
            and caustic_width > 0):
        raise InputError(f"caustic width must be positive metres, got {caustic_width!r}")
    cols = w if columns is None else int(columns)
    p_s = caustic_width / cols
    if process.sheet_thickness is not None:
        row_h = process.sheet_thickness
    elif process.layer_height > 0:
        row_h = max(1, round(p_s / process.layer_height)) * process.layer_height
    else:
        row_h = p_s
    rows = max(1, int(round(caustic_width * h / w / row_h)))
    return rows, cols, p_s, row_h


def resample_to_grid(intensity, cue, rows: int, columns: int):
    """Resample an intensity and a cue image to ``(rows, columns)`` pixels.

    Both are area-averaged (anti-aliased linear resampling of scikit-image), so a pixel of
    the coarser grid gets the mean light and the mean cue of the pixels it covers.

    Returns
    -------
    intensity, cue : ndarray of shape (rows, columns)
    """
    intensity = np.asarray(intensity, float)
    cue = np.asarray(cue, float)
    if intensity.shape == (rows, columns):
        return intensity, cue
    from skimage.transform import resize

    kw = dict(order=1, anti_aliasing=True, mode="edge", preserve_range=True)
    inten = np.clip(resize(intensity, (rows, columns), **kw), 0.0, 1.0)
    return inten, resize(cue, (rows, columns), **kw)


# --------------------------------------------------------------------------- the optics


def _with_prisms(design: LensDesign, x, w, alpha, active) -> LensDesign:
    """Return the design with new prisms, its designed quantities and errors recomputed.

    As in :func:`design.design_from_targets`: Eqs. 7, 1-4, §3.1, 10 and 11.
    """
    p = design.params
    active = np.asarray(active, bool) & (np.asarray(w) > 0)
    w = np.where(active, w, 0.0)
    x = np.where(active, x, np.nan)
    alpha = np.where(active, alpha, np.nan)
    S, p_s, z_h = float(p.overall_intensity), float(p.setup.pixel_size), float(
        p.setup.screen_distance)
    i_o, d_o, p_o = _kr.evaluate_prisms(alpha, w, active, S, p_s, z_h, design.n_cyan,
                                        design.n_red, design.n_mean)
    inten = np.asarray(design.target_intensity, float)
    quantity, target, norm = disparity_error_reference(design)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_i = np.where(active, 1.0 - i_o / np.where(active, inten, 1.0), 0.0)
    q_o = p_o if quantity == "parallax" else d_o
    e_d = np.where(active, (q_o - target) / norm, 0.0)
    return dataclasses.replace(
        design, active=active, prism_x=x, prism_width=w, alpha=alpha,
        designed_intensity=i_o, designed_disparity=d_o, designed_parallax=p_o,
        intensity_error=e_i, disparity_error=e_d)


# ------------------------------------------------------------ 1. narrow facets (merging)


def _narrow(design: LensDesign, min_feature: float):
    act = np.asarray(design.active, bool)
    return act & (np.asarray(design.prism_width) < min_feature)


def _dither_targets(design: LensDesign, min_feature: float, tolerance: float):
    """Return new target intensities, narrow pixels merged or dithered row by row.

    Along a row, the light of consecutive narrow pixels of similar disparity accumulates;
    as soon as it reaches ``I_min`` it goes to the intensity-weighted centre of the pixels
    that gave it. At the end of a run, the rest is rounded to ``I_min`` or to 0 (1-D error
    diffusion) and the rounding error carried on to the next run of the row.
    """
    inten = np.array(design.target_intensity, dtype=float)
    w = np.asarray(design.prism_width, float)
    act = np.asarray(design.active, bool)
    narrow = _narrow(design, min_feature)
    _, target, norm = disparity_error_reference(design)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(act & (w > 0), inten / w, np.nan)  # intensity per metre of facet
    original = np.asarray(design.target_intensity, float)
    stats = {"merged_pixels": 0, "runs_emitted": 0}
    for r in np.nonzero(narrow.any(axis=1))[0]:
        # each row starts its error diffusion at another phase (golden-ratio sequence,
        # mean 0), so that neighbouring rows of the same dark region do not light the same
        # columns and draw vertical stripes
        phase = (r * _GOLDEN) % 1.0 - 0.5
        _dither_row(inten[r], original[r], ratio[r], narrow[r], target[r],
                    tolerance * norm, min_feature, stats, phase)
    return np.clip(inten, 0.0, 1.0), stats


def _dither_row(inten, original, ratio, narrow, target, tol, min_feature, stats, phase=0.0):
    """Merge and dither one row in place (see :func:`_dither_targets`).

    ``phase`` (in [-½, ½)) times the first run's ``I_min`` is the row's starting error.
    """
    fallback = float(np.nanmedian(ratio)) if np.isfinite(ratio).any() else 0.0

    def emit(members, light):
        wts = np.maximum(original[members], 1e-300)
        centre = float(np.dot(wts, members) / wts.sum())
        inten[min(members, key=lambda m: abs(m - centre))] = light
        stats["runs_emitted"] += 1
        stats["merged_pixels"] += len(members) - 1

    def i_min_of(members):
        k = ratio[members]
        k = float(np.nanmean(k)) if np.isfinite(k).any() else fallback
        # the light of a facet one feature wide, with a margin for the change of the
        # transmission (Eq. 8) when the angle changes
        return k * min_feature * (1 + _EMIT_MARGIN)

    def close(members, carry):
        """End of a run: round the light left over to I_min or 0."""
        if not members:
            return carry
        i_min = i_min_of(members)
        if carry >= 0.5 * i_min and i_min > 0:
            out = min(i_min, 1.0)
            emit(members, out)
            return carry - out
        return carry

    first_narrow = np.nonzero(narrow)[0]
    carry = phase * i_min_of(first_narrow[:1].tolist()) if first_narrow.size else 0.0
    members: list[int] = []
    first = None  # disparity of the run's first pixel
    for c in range(inten.size):
        if not narrow[c]:
            carry = close(members, carry)
            members, first = [], None
            continue
        if members and abs(target[c] - first) > tol:
            carry = close(members, carry)
            members = []
        if not members:
            first = target[c]
        members.append(c)
        carry += inten[c]
        inten[c] = 0.0
        i_min = i_min_of(members)
        if carry >= i_min > 0:
            out = min(carry, 1.0)
            emit(members, out)
            carry -= out
            members = []
    close(members, carry)


def _design_again(design: LensDesign, intensity) -> LensDesign:
    from .design import StoredTargets, design_from_targets

    scale = {k: v for k, v in (design.disparity_scale or {}).items()
             if k not in ("disparity_error_quantity", "disparity_error_normaliser")}
    t = StoredTargets(intensity, np.asarray(design.target_disparity, float),
                      np.asarray(design.target_parallax, float), scale)
    return design_from_targets(t, design.params)


# ------------------------------------------------------- 2. tool clearance (2nd relaxation)


def tool_clearance(alpha, width, tool_radius: float):
    """Gap each prism needs beside its high end for a tool of radius ``tool_radius``.

    Parameters
    ----------
    alpha, width : ndarray
        Signed facet angles (rad) and facet widths (m).
    tool_radius : float
        Metres.

    Returns
    -------
    ndarray
        ``r (1 + tan(|α|/2))`` (m); see the module notes. The high end is the right end
        for α > 0 and the left end for α < 0.
    """
    a = np.abs(np.asarray(alpha, float))
    return np.where(np.isfinite(a), tool_radius * (1.0 + np.tan(0.5 * a)), 0.0) * (
        np.asarray(width) > 0)


def _row_needs(x, w, a, cols, r_tool):
    """One row's prisms in x order, the gap each pair needs and the gap it has, metres.

    ``x``, ``w``, ``a`` are the row's positions, widths and angles (W,); ``cols`` its
    active columns.
    """
    order = cols[np.argsort(x[cols], kind="stable")]
    xo, wo, ao = x[order], w[order], a[order]
    need = _row_clearances(xo, wo, ao, wo * np.tan(np.abs(ao)), r_tool)
    gaps = (xo[1:] - 0.5 * wo[1:]) - (xo[:-1] + 0.5 * wo[:-1])
    return order, need, gaps


def _row_clearances(xs, ws, als, rise, r_tool):
    """Return the gap each prism of a row (sorted by x) needs after it, metres (n − 1).

    A prism's high end needs the clearance where its neighbour's end there is lower;
    ends whose heights agree within the tool radius both get it (the planar rise
    ``w tan|α|`` is an estimate of the outline's heights), and the pair's gap is the
    larger of the two.
    """
    need = tool_clearance(als, ws, r_tool)
    right_high = als > 0
    left_high = als < 0
    gap = np.zeros(max(xs.size - 1, 0))
    for k in range(xs.size - 1):
        # the end heights above the prisms' common lowest level
        h_left = rise[k] if right_high[k] else 0.0
        h_right = rise[k + 1] if left_high[k + 1] else 0.0
        if right_high[k] and h_left > h_right - r_tool:
            gap[k] = need[k]
        if left_high[k + 1] and h_right > h_left - r_tool:
            gap[k] = max(gap[k], need[k + 1])
    return gap


def _relax_with_clearance(design: LensDesign, r_tool: float, rounds: int = 6,
                          error_balance=None):
    """Second relaxation of every row with the tool's clearances (module notes, step 2).

    The relaxation keeps the order of the prisms' centres, so a pair whose centres are
    closer than its clearance cannot be given all of it in the shifted frame at once (the
    shift would swap them): such a pair gets its centre distance less a hair, and the row
    is relaxed again, with the full clearance once the centres have moved apart.
    """
    from .relaxation import relax

    p = design.params
    quantity, target, norm = disparity_error_reference(design)
    x = np.array(design.prism_x, dtype=float)
    w = np.array(design.prism_width, dtype=float)
    a = np.array(design.alpha, dtype=float)
    act = np.asarray(design.active, bool) & (w > 0)
    aim = design.aim_x  # (H, W): the pixel centres, or a traced refinement's aims
    px = np.asarray(design.pixel_x, float)
    inten = np.where(act, design.target_intensity, 1.0)
    hair = 1e-6 * p.setup.pixel_size
    moved_rows = iterations = 0
    worst_before = 0.0
    for r in range(design.shape[0]):
        cols = np.nonzero(act[r])[0]
        if cols.size < 2:
            continue
        relaxed = False
        for _ in range(rounds):
            order, need, gaps = _row_needs(x[r], w[r], a[r], cols, r_tool)
            short = need - gaps
            if not np.any(short > _SLACK * p.setup.pixel_size):
                break
            if not relaxed:
                worst_before = max(worst_before, float(short.max()))
            need = np.minimum(need, np.diff(x[r, order]) - hair)
            shift = np.zeros(px.size)
            shift[order] = np.concatenate([[0.0], np.cumsum(np.maximum(need, 0.0))])
            res = relax(
                (x[r] - shift)[None], w[r][None], a[r][None], aim[r] - shift, act[r][None],
                inten[r][None], target[r][None], quantity=quantity, target_scale=norm,
                overall_intensity=p.overall_intensity, pixel_size=p.setup.pixel_size,
                screen_distance=p.setup.screen_distance, n_cyan=design.n_cyan,
                n_red=design.n_red, n_mean=design.n_mean, max_angle=p.max_angle,
                error_balance=p.error_balance if error_balance is None else error_balance,
                step_cap=p.step_cap,
                max_iterations=int(p.max_iterations))
            x[r] = np.where(act[r], res.prism_x[0] + shift, x[r])
            w[r] = np.where(act[r], res.prism_width[0], w[r])
            a[r] = np.where(act[r], res.alpha[0], a[r])
            iterations += int(res.history.rows_iterations.sum())
            relaxed = True
        moved_rows += relaxed
    new = _with_prisms(design, x, w, a, act)
    return new, {"rows_relaxed_again": moved_rows, "iterations": iterations,
                 "largest_missing_clearance_m": worst_before}


def clearance_shortfall(design: LensDesign, tool_radius: float) -> float:
    """Largest amount by which a gap falls short of the tool's clearance, metres (≤ 0: none).

    The check of step 2 of the module notes, on any design.
    """
    x = np.asarray(design.prism_x, float)
    w = np.asarray(design.prism_width, float)
    a = np.asarray(design.alpha, float)
    act = np.asarray(design.active, bool) & (w > 0)
    worst = -math.inf
    for r in range(design.shape[0]):
        cols = np.nonzero(act[r])[0]
        if cols.size < 2:
            continue
        _, need, gaps = _row_needs(x[r], w[r], a[r], cols, tool_radius)
        worst = max(worst, float(np.max(need - gaps)))
    return worst if math.isfinite(worst) else 0.0


# ------------------------------------------------------------------------------ constrain


def _light(design: LensDesign):
    """Total designed light, in units of pixel-intensities (Σ I_o)."""
    return float(np.nansum(np.where(design.active, design.designed_intensity, 0.0)))


def constrain(design: LensDesign, process: FabricationProcess, *, alignment="common-height",
              merge_tolerance: float = MERGE_TOLERANCE, max_passes: int = MAX_PASSES,
              clearance_balance: float = CLEARANCE_BALANCE):
    """Make a relaxed design fit a fabrication process (module notes, steps 1 and 2).

    Parameters
    ----------
    design : LensDesign
        A relaxed design (:func:`design.design`).
    process : FabricationProcess
        Its ``min_feature`` and ``tool_radius`` (metres) are used.
    alignment : str
        The geometry's alignment (Fig. 10): the tool's clearances apply to the vertical
        steps of ``"common-height"`` and ``"threshold"``; ``"thick"`` has none.
    merge_tolerance : float
        Disparities of a merged run agree within this fraction of max|D|.
    max_passes : int
        Rounds of merging and relaxing.
    clearance_balance : float
        Smallest ω^l of the second relaxation (the design's own ω^l when larger).

    Returns
    -------
    design : LensDesign
        No active prism narrower than ``process.min_feature``; where the tool needs room,
        the gaps of step 2. Targets are the merged and dithered ones.
    report : dict
        JSON-ready: ``narrow_before`` (prisms narrower than the feature before),
        ``merged_pixels``, ``runs_emitted``, ``removed_prisms`` and ``removed_light``
        (Σ I_o of prisms removed at the end), ``passes``, ``second_relaxation`` (rows
        relaxed again, iterations, the largest clearance that was missing),
        ``clearance_shortfall_m`` (≤ 0 when every clearance is kept), and what the
        constraints cost against the unconstrained design: ``light_kept`` (Σ I_o after /
        before), ``intensity_error_mean`` and ``disparity_error_mean`` before and after.
    """
    if not isinstance(design, LensDesign):
        raise InputError("constrain needs a LensDesign; run design.design first")
    if not isinstance(process, FabricationProcess):
        raise InputError("constrain needs a FabricationProcess; use process.get_process(...)")
    start = design
    min_f = float(process.min_feature)
    r_tool = float(process.tool_radius) if alignment != "thick" else 0.0
    report = {"narrow_before": int(_narrow(design, min_f).sum()) if min_f > 0 else 0,
              "merged_pixels": 0, "runs_emitted": 0, "passes": 0}
    second = {"rows_relaxed_again": 0, "iterations": 0, "largest_missing_clearance_m": 0.0}
    for _ in range(max_passes):
        narrow = _narrow(design, min_f) if min_f > 0 else np.zeros(design.shape, bool)
        if narrow.any():
            inten, st = _dither_targets(design, min_f, merge_tolerance)
            report["merged_pixels"] += st["merged_pixels"]
            report["runs_emitted"] += st["runs_emitted"]
            design = _design_again(design, inten)
        if r_tool > 0:
            design, s2 = _relax_with_clearance(
                design, r_tool,
                error_balance=max(design.params.error_balance, clearance_balance))
            second["rows_relaxed_again"] += s2["rows_relaxed_again"]
            second["iterations"] += s2["iterations"]
            second["largest_missing_clearance_m"] = max(second["largest_missing_clearance_m"],
                                                        s2["largest_missing_clearance_m"])
        report["passes"] += 1
        if not (min_f > 0 and _narrow(design, min_f).any()):
            break
    # whatever is still too narrow goes (removing a prism never makes an overlap)
    narrow = _narrow(design, min_f) if min_f > 0 else np.zeros(design.shape, bool)
    removed_light = float(np.nansum(np.where(narrow, design.designed_intensity, 0.0)))
    if narrow.any():
        design = _with_prisms(design, design.prism_x, design.prism_width, design.alpha,
                              np.asarray(design.active, bool) & ~narrow)
    report["removed_prisms"] = int(narrow.sum())
    report["removed_light"] = removed_light
    report["second_relaxation"] = second
    report["clearance_shortfall_m"] = (clearance_shortfall(design, r_tool) if r_tool > 0
                                       else 0.0)
    before, after = _light(start), _light(design)
    report["light_kept"] = after / before if before > 0 else 1.0
    report["intensity_error_mean"] = {
        "before": float(np.mean(np.abs(start.intensity_error[start.active])))
        if start.active.any() else 0.0,
        "relative_l1_vs_original_target": _error_vs(start, design),
    }
    report["disparity_error_mean"] = {
        "before": float(np.mean(np.abs(start.disparity_error[start.active])))
        if start.active.any() else 0.0,
        "after": float(np.mean(np.abs(design.disparity_error[design.active])))
        if design.active.any() else 0.0,
    }
    report["process"] = process.to_dict()
    return design, report


def _error_vs(start: LensDesign, design: LensDesign) -> float:
    """Return the relative L1 error ``Σ|I_o − I| / Σ I`` against the unconstrained targets.

    Both are averaged over runs of ``_RUN`` pixels along the row first (merging moves
    light by a pixel or two, which the sun's blur averages).
    """
    t = np.where(start.active, start.target_intensity, 0.0)
    o = np.where(design.active, design.designed_intensity, 0.0)
    k = np.ones(_RUN) / _RUN
    from scipy.ndimage import convolve1d

    tb = convolve1d(t, k, axis=1, mode="constant")
    ob = convolve1d(o, k, axis=1, mode="constant")
    total = float(tb.sum())
    return float(np.abs(ob - tb).sum()) / total if total > 0 else 0.0


#: Run length (pixels) over which the error against the original target is averaged.
_RUN = 3
