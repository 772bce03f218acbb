"""Fabrication post-processing of a designed lens and the dithering pre-process (paper §5).

Three optional steps, all pure functions on arrays or a :class:`LensDesign`:

1. **Merging dark pixels** (§5, "small prisms can be avoided by merging several
   neighboring dark pixels with a similar depth value to a single brighter pixel"), a
   pre-process on the physical targets: :func:`merge_dark_pixels`. Within a row, a run of
   neighbouring lit pixels darker than ``dark_threshold`` whose cue values lie within
   ``merge_disparity_tolerance · max|D|`` of each other becomes one pixel carrying the
   run's summed intensity, at the run's intensity-weighted centre column, with the run's
   intensity-weighted mean cue; the other pixels of the run get intensity 0 (no prism).
   The intensity of every row is conserved, and by Eq. 7 (``w = I S p_s / c_t``) so is,
   up to the variation of c_t, the facet width, i.e. the light of the row.
2. **Swapping prisms** (§5, Fig. 11a): :func:`swap_prisms`. If a prism whose angle differs
   by more than ``swap_angle`` from both x-neighbours sits between two prisms whose angles
   agree within ``swap_angle``, it exchanges its x order with the neighbour on the side
   where the swap introduces the lower disparity error.
3. **Closing small gaps** (§5, Fig. 11b): :func:`close_small_gaps`. Gaps between groups of
   touching prisms narrower than ``min_prism_width``, and the gaps next to groups
   narrower than ``min_prism_width`` (small isolated prisms, small groups), are closed
   by moving one group (or both, half way each) until they touch.

Every move keeps each prism's pixel and width and re-solves its angle so that its light
still lands on the pixel: ``|α| = solve_mag(|Δx|, QUANTITY_SHIFT, w, z_h, n_c, n_r,
α_max)`` with ``Δx = x_pix - x`` and the sign of Δx (Eq. 5 at the facet centre's height
``z_h + (w/2) tan|α|``, Fig. 8a). The disparity then follows from Eqs. 1-4 (or the
parallax motion of §3.1 in ``parallax`` mode), and the disparity error is Eq. 11 as
corrected in :mod:`anaglyph_caustics.design`, ``e_d = (D_o - D) / max|D|``. As the paper
says, "in cases where the disparity error would exceed a threshold (0.2 max|D(u,v)|),
these strategies are not applied": a move is made only if every moved prism ends with
``|e_d| <= max_disparity_error`` and ``|α| <= α_max``. Moves keep the prisms inside the
interval they occupied (swap) or move them towards a neighbour by exactly the gap
(closing), so they never create an overlap.

The x order of a row's prisms is no longer the column order after a swap; the geometry
stage sorts the prisms of a row by x (``geometry.build``), so this is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ._kernels import prism as _kp
from ._kernels import relax as _kr
from .design import disparity_error_reference
from .design_types import LensDesign
from .errors import InputError
from .relaxation import ACCEPTED_OVERLAP_TOLERANCE

__all__ = [
    "PostprocessParameters",
    "merge_dark_pixels",
    "swap_prisms",
    "close_small_gaps",
    "postprocess",
]

#: Neighbouring prisms closer than this (m) count as touching (one group).
TOUCH_TOLERANCE = 1e-12
#: A prism's light may miss its pixel centre by at most this much (m) after a move.
LANDING_TOLERANCE = 1e-9


@dataclass(frozen=True)
class PostprocessParameters:
    """Settings of the fabrication post-processing (paper §5, Fig. 11).

    Parameters
    ----------
    swap : bool
        Apply :func:`swap_prisms` (Fig. 11a). Default True.
    close_gaps : bool
        Apply :func:`close_small_gaps` (Fig. 11b). Default True.
    merge_dark : bool
        Apply :func:`merge_dark_pixels` to the design's targets and design again. Default
        False (it changes the image, not only the lens).
    swap_angle_deg : float
        The paper's "similar angle", degrees (default 5°): the two neighbours must agree
        within it, and the middle prism must differ from both by more than it.
    max_disparity_error : float
        Largest |e_d| (fraction of max|D|, Eq. 11) any moved prism may end with; the
        paper's 0.2 max|D(u,v)|. Default 0.2.
    min_prism_width : float
        Metres (default 0.3 mm, twice the paper's laser radius of 0.15 mm). Gaps narrower
        than this, and groups of touching prisms narrower than this, are closed.
    dark_threshold : float
        Pixels with 0 < I < dark_threshold are dark (merge candidates). Default 0.25.
    merge_disparity_tolerance : float
        Cue values within a merged run may spread by at most this fraction of max|D| (over
        the lit pixels). Default 0.05.
    merge_max_pixels : int
        Longest run merged into one pixel. Default 4.
    max_passes : int
        Passes of the swap over a row (each swap lowers the row's angle variation, so it
        stops earlier). Default 20.

    Examples
    --------
    >>> from anaglyph_caustics import PostprocessParameters
    >>> PostprocessParameters().replace(swap=False).swap
    False
    """

    swap: bool = True
    close_gaps: bool = True
    merge_dark: bool = False
    swap_angle_deg: float = 5.0
    max_disparity_error: float = 0.2
    min_prism_width: float = 0.3e-3
    dark_threshold: float = 0.25
    merge_disparity_tolerance: float = 0.05
    merge_max_pixels: int = 4
    max_passes: int = 20

    def __post_init__(self):
        for name in ("swap", "close_gaps", "merge_dark"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(
                    f"postprocess {name} must be True or False, got {getattr(self, name)!r}"
                )

        def number(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"postprocess {name} must be a finite number, got {v!r}")
            return float(v)

        if not (0.0 < number("swap_angle_deg") < 90.0):
            raise InputError(
                f"swap_angle_deg must lie between 0 and 90 degrees, got {self.swap_angle_deg}; "
                "the paper uses 5"
            )
        if not (number("max_disparity_error") > 0.0):
            raise InputError(
                f"max_disparity_error must be a positive fraction of max|D|, got "
                f"{self.max_disparity_error}; the paper uses 0.2"
            )
        if not (number("min_prism_width") >= 0.0):
            raise InputError(
                f"min_prism_width must be >= 0 metres, got {self.min_prism_width}; "
                "give e.g. 0.3e-3 for 0.3 mm"
            )
        if not (0.0 < number("dark_threshold") <= 1.0):
            raise InputError(
                f"dark_threshold must lie in (0, 1], got {self.dark_threshold}; "
                "intensities are in [0, 1]"
            )
        if not (number("merge_disparity_tolerance") >= 0.0):
            raise InputError(
                f"merge_disparity_tolerance must be >= 0 (fraction of max|D|), got "
                f"{self.merge_disparity_tolerance}"
            )
        for name in ("merge_max_pixels", "max_passes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"postprocess {name} must be a positive integer, got {v!r}")
        if self.merge_max_pixels < 2:
            raise InputError(
                f"merge_max_pixels must be at least 2 (a run of one pixel is not merged), "
                f"got {self.merge_max_pixels}"
            )

    @property
    def swap_angle(self) -> float:
        """``swap_angle_deg`` in radians."""
        return math.radians(self.swap_angle_deg)

    def replace(self, **changes: object) -> "PostprocessParameters":
        """Copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready description (metres, degrees where the name says so)."""
        return {
            "swap": self.swap,
            "close_gaps": self.close_gaps,
            "merge_dark": self.merge_dark,
            "swap_angle_deg": float(self.swap_angle_deg),
            "max_disparity_error": float(self.max_disparity_error),
            "max_disparity_error_unit": "fraction of max|D| (Eq. 11)",
            "min_prism_width_m": float(self.min_prism_width),
            "dark_threshold": float(self.dark_threshold),
            "merge_disparity_tolerance": float(self.merge_disparity_tolerance),
            "merge_max_pixels": int(self.merge_max_pixels),
            "max_passes": int(self.max_passes),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "PostprocessParameters":
        """Inverse of :meth:`to_dict`."""
        return cls(
            swap=d["swap"],
            close_gaps=d["close_gaps"],
            merge_dark=d["merge_dark"],
            swap_angle_deg=d["swap_angle_deg"],
            max_disparity_error=d["max_disparity_error"],
            min_prism_width=d["min_prism_width_m"],
            dark_threshold=d["dark_threshold"],
            merge_disparity_tolerance=d["merge_disparity_tolerance"],
            merge_max_pixels=d["merge_max_pixels"],
            max_passes=d["max_passes"],
        )


def _check_params(params):
    if params is None:
        return PostprocessParameters()
    if not isinstance(params, PostprocessParameters):
        raise InputError(
            "params must be a PostprocessParameters; build one with PostprocessParameters(...)"
        )
    return params


# --------------------------------------------------------------------------- merge (§5)


def _merge_plan(intensity, cue, params):
    """Find the runs to merge: a list of ``(row, cols (k,), centre_col)``.

    A run is a maximal stretch of neighbouring columns with ``0 < I < dark_threshold``
    whose cue spread is within the tolerance, whose summed intensity is at most 1, and at
    most ``merge_max_pixels`` long; runs are grown greedily from the left.
    """
    lit = intensity > 0.0
    scale = float(np.max(np.abs(cue[lit]))) if lit.any() else 0.0
    tol = params.merge_disparity_tolerance * scale
    plan = []
    H, W = intensity.shape
    for r in range(H):
        c = 0
        while c < W:
            if not (0.0 < intensity[r, c] < params.dark_threshold):
                c += 1
                continue
            cols = [c]
            lo = hi = cue[r, c]
            total = intensity[r, c]
            k = c + 1
            while k < W and len(cols) < params.merge_max_pixels:
                i = intensity[r, k]
                if not (0.0 < i < params.dark_threshold):
                    break
                nlo, nhi = min(lo, cue[r, k]), max(hi, cue[r, k])
                if nhi - nlo > tol or total + i > 1.0:
                    break
                cols.append(k)
                lo, hi, total = nlo, nhi, total + i
                k += 1
            if len(cols) >= 2:
                cols_a = np.asarray(cols)
                wts = intensity[r, cols_a]
                centre = int(np.rint(np.sum(wts * cols_a) / np.sum(wts)))
                plan.append((r, cols_a, centre))
            c = k
    return plan


def _apply_plan(plan, intensity, fields):
    """Apply :func:`_merge_plan`'s runs to the intensity and to cue images ``fields``."""
    inten = intensity.copy()
    out = [f.copy() for f in fields]
    mask = np.zeros(intensity.shape, bool)
    for r, cols, centre in plan:
        wts = intensity[r, cols]
        total = math.fsum(wts)
        for f_in, f_out in zip(fields, out, strict=True):
            f_out[r, centre] = float(np.sum(wts * f_in[r, cols]) / np.sum(wts))
        inten[r, cols] = 0.0
        inten[r, centre] = total
        mask[r, cols] = True
        mask[r, centre] = False
    return inten, out, mask


def _image(name, a, shape=None):
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.size == 0:
        raise InputError(f"{name} must be a non-empty 2-D image, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise InputError(f"{name} has shape {a.shape} but the intensity has {shape}; give one size")
    return a


def merge_dark_pixels(intensity, disparity, params: PostprocessParameters | None = None):
    """Merge runs of dark pixels of similar depth into single brighter pixels (§5).

    Dithering-like pre-process of the physical targets: within each row, neighbouring
    pixels with ``0 < I < dark_threshold`` whose disparities spread by at most
    ``merge_disparity_tolerance · max|D|`` (max over lit pixels), at most
    ``merge_max_pixels`` of them and with a summed intensity of at most 1, become one pixel
    at the run's intensity-weighted centre column ``round(Σ I_k c_k / Σ I_k)``. It carries
    the summed intensity ``Σ I_k`` (so the intensity of every row is conserved) and the
    intensity-weighted mean disparity; the other pixels of the run get intensity 0 (no
    prism) and keep their disparity.

    Parameters
    ----------
    intensity : ndarray of shape (H, W)
        Target intensity in [0, 1].
    disparity : ndarray of shape (H, W)
        Target disparity, metres (or any cue: only its spread relative to max|D| counts).
    params : PostprocessParameters, optional

    Returns
    -------
    intensity : ndarray of shape (H, W)
        In [0, 1], with the same sum per row.
    disparity : ndarray of shape (H, W)
        Metres; changed only at the merged pixels.
    merged_mask : ndarray of shape (H, W), bool
        Pixels that lost their intensity to a merged pixel.
    """
    params = _check_params(params)
    inten = _image("intensity", intensity)
    disp = _image("disparity", disparity, inten.shape)
    if not np.all(np.isfinite(inten)) or inten.min() < 0.0 or inten.max() > 1.0:
        raise InputError("intensity must be finite and in [0, 1]; normalise the image first")
    if not np.all(np.isfinite(disp[inten > 0])):
        raise InputError("disparity has NaN or infinite values at lit pixels; fill them first")
    plan = _merge_plan(inten, disp, params)
    new_i, (new_d,), mask = _apply_plan(plan, inten, [disp])
    return new_i, new_d, mask


# --------------------------------------------------------------------------- row state


class _Optics:
    """Constants of a design and the per-prism optics used by the moves."""

    def __init__(self, design: LensDesign):
        p = design.params
        self.z_h = float(p.setup.screen_distance)
        self.n_c = float(design.n_cyan)
        self.n_r = float(design.n_red)
        self.a_max = float(p.max_angle)
        self.quantity, self.target, self.q_scale = disparity_error_reference(design)

    def alpha(self, dx, w):
        """Signed α sending a facet's light to offset ``dx`` (Eq. 5); NaN if out of reach.

        ``w`` is the facet width (m); ``dx = x_pix - x`` (m).
        """
        a = _kp.solve_mag(abs(dx), _kp.QUANTITY_SHIFT, w, self.z_h, self.n_c, self.n_r, self.a_max)
        if math.isnan(a):
            return math.nan
        return a if dx >= 0.0 else -a

    def error(self, alpha, w, r, c):
        """e_d of Eq. 11 (corrected) for a prism of angle ``alpha``, width ``w`` at (r, c)."""
        a = abs(alpha)
        s = 1.0 if alpha >= 0.0 else -1.0
        if self.quantity == "parallax":
            q = s * _kp.parallax_mag(a, self.n_c, self.n_r)
        else:
            q = s * _kp.disparity_mag(a, w, self.z_h, self.n_c, self.n_r)
        return (q - self.target[r, c]) / self.q_scale


class _Row:
    """Mutable copy of one row: columns in x order, positions, widths, angles, errors."""

    def __init__(self, design, r, opt, x, alpha):
        self.r = r
        act = np.asarray(design.active[r], bool) & (np.asarray(design.prism_width[r]) > 0)
        cols = np.nonzero(act)[0]
        order = np.argsort(x[r, cols], kind="stable")
        self.cols = list(cols[order])
        self.xp = np.asarray(design.pixel_x, float)
        self.w = np.asarray(design.prism_width[r], float)
        self.x = x[r]
        self.alpha = alpha[r]
        self.opt = opt

    def left(self, k):
        c = self.cols[k]
        return self.x[c] - 0.5 * self.w[c]

    def right(self, k):
        c = self.cols[k]
        return self.x[c] + 0.5 * self.w[c]

    def trial(self, c, x_new):
        """(α, e_d) of prism column ``c`` moved to ``x_new``; α NaN if out of reach."""
        a = self.opt.alpha(self.xp[c] - x_new, self.w[c])
        if math.isnan(a):
            return a, math.inf
        return a, self.opt.error(a, self.w[c], self.r, c)


def _variation(alphas):
    return float(np.sum(np.abs(np.diff(alphas)))) if len(alphas) > 1 else 0.0


# --------------------------------------------------------------------------- swap (Fig. 11a)


def _swap_row(row: _Row, params, changed):
    """Swap pass(es) over one row; returns the number of swaps and updates ``changed``."""
    thr = params.max_disparity_error
    sa = params.swap_angle
    swaps = 0
    for _ in range(params.max_passes):
        did = 0
        k = 1
        while k < len(row.cols) - 1:
            cl, cm, cr = row.cols[k - 1], row.cols[k], row.cols[k + 1]
            al, am, ar = row.alpha[cl], row.alpha[cm], row.alpha[cr]
            if not (abs(al - ar) <= sa and abs(am - al) > sa and abs(am - ar) > sa):
                k += 1
                continue
            best = None
            for kp in (k - 1, k):  # swap the pair (kp, kp + 1)
                cp, cq = row.cols[kp], row.cols[kp + 1]
                lo, hi = row.left(kp), row.right(kp + 1)
                xq = lo + 0.5 * row.w[cq]  # q becomes the left one
                xpp = hi - 0.5 * row.w[cp]
                aq, eq = row.trial(cq, xq)
                ap, ep = row.trial(cp, xpp)
                if math.isnan(aq) or math.isnan(ap) or max(abs(eq), abs(ep)) > thr:
                    continue
                j0, j1 = max(0, kp - 1), min(len(row.cols), kp + 3)
                before = [row.alpha[c] for c in row.cols[j0:j1]]
                after = list(before)
                after[kp - j0], after[kp + 1 - j0] = aq, ap
                if _variation(after) >= _variation(before):
                    continue
                cost = max(abs(eq), abs(ep))
                if best is None or cost < best[0]:
                    best = (cost, kp, cp, cq, xq, xpp, aq, ap)
            if best is None:
                k += 1
                continue
            _, kp, cp, cq, xq, xpp, aq, ap = best
            row.x[cq], row.x[cp] = xq, xpp
            row.alpha[cq], row.alpha[cp] = aq, ap
            row.cols[kp], row.cols[kp + 1] = cq, cp
            changed[row.r, cp] = changed[row.r, cq] = True
            did += 1
            k += 1
        swaps += did
        if did == 0:
            break
    return swaps


# --------------------------------------------------------------------------- gaps (Fig. 11b)


def _groups(row: _Row):
    """Index ranges ``[start, stop)`` (in x order) of groups of touching prisms."""
    groups = []
    start = 0
    for k in range(1, len(row.cols)):
        if row.left(k) - row.right(k - 1) > TOUCH_TOLERANCE:
            groups.append((start, k))
            start = k
    if row.cols:
        groups.append((start, len(row.cols)))
    return groups


def _close_row(row: _Row, params, changed):
    """Close small gaps in one row; returns the number of gaps closed."""
    thr = params.max_disparity_error
    mw = params.min_prism_width
    closed = 0
    rejected = set()
    while True:
        groups = _groups(row)
        cand = []
        for gi in range(len(groups) - 1):
            (a0, a1), (b0, b1) = groups[gi], groups[gi + 1]
            gap = row.left(b0) - row.right(a1 - 1)
            small = (
                gap < mw
                or row.right(a1 - 1) - row.left(a0) < mw
                or row.right(b1 - 1) - row.left(b0) < mw
            )
            key = (row.cols[a1 - 1], row.cols[b0])
            if small and key not in rejected:
                cand.append((gap, gi, key))
        if not cand:
            return closed
        cand.sort()
        applied = False
        touched = set()  # groups moved or merged in this sweep: their gaps wait
        for gap, gi, key in cand:
            if gi in touched or gi + 1 in touched:
                continue
            (a0, a1), (b0, b1) = groups[gi], groups[gi + 1]
            best = None
            # (shift of the left group, shift of the right group)
            for sl, sr in ((gap, 0.0), (0.0, -gap), (0.5 * gap, -0.5 * gap)):
                moves = []
                ok = True
                for k0, k1, s in ((a0, a1, sl), (b0, b1, sr)):
                    if s == 0.0:
                        continue
                    for k in range(k0, k1):
                        c = row.cols[k]
                        a, e = row.trial(c, row.x[c] + s)
                        if math.isnan(a) or abs(e) > thr:
                            ok = False
                            break
                        moves.append((c, row.x[c] + s, a, abs(e)))
                    if not ok:
                        break
                if not ok:
                    continue
                cost = max(m[3] for m in moves)
                if best is None or cost < best[0]:
                    best = (cost, moves)
            if best is None:
                rejected.add(key)
                continue
            for c, xn, a, _ in best[1]:
                row.x[c] = xn
                row.alpha[c] = a
                changed[row.r, c] = True
            closed += 1
            applied = True
            touched.update((gi, gi + 1))
        if not applied:
            return closed


# --------------------------------------------------------------------------- rebuild


def _rebuild(design: LensDesign, x, alpha, changed) -> LensDesign:
    """Return the design with new positions and angles of the ``changed`` prisms.

    Their designed quantities and errors are recomputed as in
    :func:`design.design_from_targets` (Eqs. 7, 1-4, §3.1, 10, 11); unchanged prisms keep
    their values bit for bit.
    """
    p = design.params
    n_c, n_r, n_m = design.n_cyan, design.n_red, design.n_mean
    active = np.asarray(design.active, bool)
    w = np.asarray(design.prism_width, float)
    S = float(p.overall_intensity)
    p_s = float(p.setup.pixel_size)
    z_h = float(p.setup.screen_distance)
    i_o, d_o, p_o = _kr.evaluate_prisms(alpha, w, active, S, p_s, z_h, n_c, n_r, n_m)
    inten = np.asarray(design.target_intensity, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_i = np.where(active, 1.0 - i_o / np.where(active, inten, 1.0), 0.0)
    opt = _Optics(design)
    q_o = p_o if opt.quantity == "parallax" else d_o
    e_d = np.where(active, (q_o - opt.target) / opt.q_scale, 0.0)
    ch = np.asarray(changed, bool) & active

    def keep(new, old):
        return np.where(ch, new, np.asarray(old, float))

    return dataclasses.replace(
        design,
        alpha=keep(alpha, design.alpha),
        prism_x=keep(x, design.prism_x),
        designed_intensity=keep(i_o, design.designed_intensity),
        designed_disparity=keep(d_o, design.designed_disparity),
        designed_parallax=keep(p_o, design.designed_parallax),
        intensity_error=keep(e_i, design.intensity_error),
        disparity_error=keep(e_d, design.disparity_error),
    )


def _check_design(design):
    if not isinstance(design, LensDesign):
        raise InputError(
            f"postprocessing needs a LensDesign, got {type(design).__name__}; "
            "run design.design first"
        )


def _run_rows(design, params, step):
    x = np.array(design.prism_x, dtype=float, copy=True)
    alpha = np.array(design.alpha, dtype=float, copy=True)
    changed = np.zeros(design.shape, bool)
    opt = _Optics(design)
    count = 0
    for r in range(design.shape[0]):
        row = _Row(design, r, opt, x, alpha)
        count += step(row, params, changed)
    return x, alpha, changed, count


def swap_prisms(design: LensDesign, params: PostprocessParameters | None = None) -> LensDesign:
    """Swap prisms to obtain longer runs of similar angles (paper §5, Fig. 11a).

    For three x-neighbours (l, m, r) of a row with ``|α_l - α_r| <= swap_angle`` and
    ``|α_m - α_l|, |α_m - α_r| > swap_angle``, the middle prism exchanges its x order with
    l or r. The pair is re-packed into the interval it occupied, ``[left edge of the left
    one, right edge of the right one]`` (the gap between them, if any, stays between
    them), each prism keeps its pixel and width, and its angle is re-solved from Eq. 5 so
    its light still lands on its pixel. Of the two sides, the one with the lower
    resulting max |e_d| (Eq. 11) is taken; a swap is made only if both moved prisms stay
    within ``max_disparity_error`` and |α| <= α_max, and if it lowers the total angle
    variation ``Σ |α_{k+1} - α_k|`` of the prisms around it.

    Parameters
    ----------
    design : LensDesign
    params : PostprocessParameters, optional

    Returns
    -------
    LensDesign
        Same pixels, widths, targets; new ``prism_x`` (H, W, m), ``alpha`` (H, W, rad) and
        designed intensity / disparity / parallax and errors.
    """
    _check_design(design)
    params = _check_params(params)
    x, alpha, changed, n = _run_rows(design, params, _swap_row)
    return design if n == 0 else _rebuild(design, x, alpha, changed)


def close_small_gaps(design: LensDesign, params: PostprocessParameters | None = None) -> LensDesign:
    """Close small gaps and attach small isolated prisms to their neighbours (§5, Fig. 11b).

    Touching prisms (gap <= 1 pm) form groups. A gap between two groups is a candidate
    when it is narrower than ``min_prism_width`` or when one of the two groups is narrower
    than ``min_prism_width`` (a small isolated prism or small group). Candidates are taken
    smallest first and closed by moving the right group left by the gap, the left group
    right by it, or both by half of it, whichever gives the lowest max |e_d| (Eq. 11) of
    the moved prisms while every moved prism keeps ``|e_d| <= max_disparity_error`` and
    |α| <= α_max; angles are re-solved from Eq. 5 so the light still lands on each
    prism's pixel. Moving a group towards its neighbour by at most the gap never creates
    an overlap. Repeats until no candidate can be closed (each closure merges two groups,
    so at most W - 1 closures per row). Each sweep closes, smallest first, the candidate
    gaps whose two groups no earlier closure of the sweep has touched.

    Parameters
    ----------
    design : LensDesign
    params : PostprocessParameters, optional

    Returns
    -------
    LensDesign
    """
    _check_design(design)
    params = _check_params(params)
    x, alpha, changed, n = _run_rows(design, params, _close_row)
    return design if n == 0 else _rebuild(design, x, alpha, changed)


def _check_rows(design: LensDesign):
    """Raise if neighbours overlap or a prism's light misses its pixel (internal error)."""
    opt = _Optics(design)
    act = np.asarray(design.active, bool) & (np.asarray(design.prism_width) > 0)
    worst_overlap = 0.0
    worst_miss = 0.0
    for r in range(design.shape[0]):
        cols = np.nonzero(act[r])[0]
        if cols.size == 0:
            continue
        x = design.prism_x[r, cols]
        w = design.prism_width[r, cols]
        o = np.argsort(x, kind="stable")
        xl, xr = (x - 0.5 * w)[o], (x + 0.5 * w)[o]
        if cols.size > 1:
            worst_overlap = max(worst_overlap, float(np.max(xr[:-1] - xl[1:])))
        for c in cols:
            a = design.alpha[r, c]
            s = 1.0 if a >= 0 else -1.0
            shift = s * _kp.shift_mean_mag(
                abs(a), design.prism_width[r, c], opt.z_h, opt.n_c, opt.n_r
            )
            worst_miss = max(worst_miss, abs(design.prism_x[r, c] + shift - design.pixel_x[c]))
    if worst_overlap > ACCEPTED_OVERLAP_TOLERANCE or worst_miss > LANDING_TOLERANCE:
        raise RuntimeError(
            f"postprocessing broke the lens (overlap {worst_overlap:.3g} m, landing miss "
            f"{worst_miss:.3g} m); please report this"
        )
    return worst_overlap, worst_miss


def _statistics(design: LensDesign, min_width):
    """Count the groups of touching prisms, small gaps and groups, and the angle variation.

    ``min_width`` (m) is the limit below which gaps and groups count as small.
    """
    groups = small_gaps = small_groups = 0
    variation = 0.0
    act = np.asarray(design.active, bool) & (np.asarray(design.prism_width) > 0)
    for r in range(design.shape[0]):
        cols = np.nonzero(act[r])[0]
        if cols.size == 0:
            continue
        o = np.argsort(design.prism_x[r, cols], kind="stable")
        c = cols[o]
        xl = design.prism_x[r, c] - 0.5 * design.prism_width[r, c]
        xr = design.prism_x[r, c] + 0.5 * design.prism_width[r, c]
        gap = xl[1:] - xr[:-1]
        split = np.nonzero(gap > TOUCH_TOLERANCE)[0]
        starts = np.concatenate([[0], split + 1])
        stops = np.concatenate([split + 1, [c.size]])
        groups += starts.size
        small_gaps += int(np.sum(gap[split] < min_width))
        small_groups += int(np.sum(xr[stops - 1] - xl[starts] < min_width))
        variation += float(np.sum(np.abs(np.diff(design.alpha[r, c]))))
    return {
        "groups": int(groups),
        "small_gaps": int(small_gaps),
        "small_groups": int(small_groups),
        "angle_variation_rad": variation,
    }


def postprocess(design: LensDesign, params: PostprocessParameters | None = None):
    """Apply the enabled §5 steps: merge dark pixels (and design again), swap, close gaps.

    Parameters
    ----------
    design : LensDesign
    params : PostprocessParameters, optional
        Defaults to ``PostprocessParameters()`` (swap and close gaps, no merge).

    Returns
    -------
    design : LensDesign
        No overlaps (beyond 1 nm), every active prism's light on its own pixel, designed
        quantities and errors recomputed (Eqs. 7, 1-4, 10, 11).
    report : dict
        ``merged_runs``, ``merged_pixels`` (pixels that lost their prism), ``swaps``,
        ``gaps_closed``, ``changed_prisms``, ``max_disparity_error`` (max |e_d| after),
        ``max_disparity_error_introduced`` (max |e_d| of the moved prisms; 0 if none),
        ``max_disparity_error_increase`` (max of |e_d| after - before over moved prisms),
        ``max_intensity_error_increase`` (the same for |e_i| of Eq. 10: widths are kept,
        but the transmission c_t of Eq. 8 follows the new angle),
        ``max_overlap_m``, ``max_landing_miss_m``, ``before`` and ``after`` (each a dict
        of ``groups`` of touching prisms, ``small_gaps`` and ``small_groups`` narrower than
        ``min_prism_width``, and ``angle_variation_rad`` = Σ over rows of
        Σ |α_{k+1} - α_k| in x order) and ``parameters``.
    """
    from .design import StoredTargets, design_from_targets

    _check_design(design)
    params = _check_params(params)
    report = {"merged_runs": 0, "merged_pixels": 0, "swaps": 0, "gaps_closed": 0}
    if params.merge_dark:
        opt = _Optics(design)
        inten = np.asarray(design.target_intensity, float)
        plan = _merge_plan(inten, opt.target, params)
        if plan:
            new_i, (new_d, new_p), mask = _apply_plan(
                plan,
                inten,
                [
                    np.asarray(design.target_disparity, float),
                    np.asarray(design.target_parallax, float),
                ],
            )
            scale = {
                k: v
                for k, v in design.disparity_scale.items()
                if k not in ("disparity_error_quantity", "disparity_error_normaliser")
            }
            design = design_from_targets(StoredTargets(new_i, new_d, new_p, scale), design.params)
            report["merged_runs"] = len(plan)
            report["merged_pixels"] = int(mask.sum())
    start = design
    report["before"] = _statistics(design, params.min_prism_width)
    changed = np.zeros(design.shape, bool)
    for enabled, step, key in (
        (params.swap, _swap_row, "swaps"),
        (params.close_gaps, _close_row, "gaps_closed"),
    ):
        if not enabled:
            continue
        x, alpha, ch, n = _run_rows(design, params, step)
        report[key] = int(n)
        if n:
            design = _rebuild(design, x, alpha, ch)
            changed |= ch
    overlap, miss = _check_rows(design)
    after = np.abs(design.disparity_error)
    before = np.abs(start.disparity_error)
    report["changed_prisms"] = int(changed.sum())
    report["max_disparity_error"] = (
        float(after[design.active].max()) if design.active.any() else 0.0
    )
    report["max_disparity_error_introduced"] = float(after[changed].max()) if changed.any() else 0.0
    report["max_disparity_error_increase"] = (
        float((after - before)[changed].max()) if changed.any() else 0.0
    )
    ei_after = np.abs(design.intensity_error)
    ei_before = np.abs(start.intensity_error)
    report["max_intensity_error_increase"] = (
        float((ei_after - ei_before)[changed].max()) if changed.any() else 0.0
    )
    report["max_overlap_m"] = max(overlap, 0.0)
    report["max_landing_miss_m"] = float(miss)
    report["after"] = _statistics(design, params.min_prism_width)
    report["parameters"] = params.to_dict()
    return design, report
