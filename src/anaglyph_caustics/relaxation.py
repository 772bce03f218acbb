"""Relaxation of overlapping prisms, row by row (paper §4, Algorithm A1 lines 5-10).

Every row of the lens is relaxed on its own (rows run in parallel in numba). The prisms of
a row are sorted by their initial facet-centre position; this order never changes. Two
neighbours ``i < j`` overlap by ``δ = (x_i + w_i/2) - (x_j - w_j/2)``. One iteration is
two passes (§4):

1. left to right over the pairs, moving only the right prism of an overlapping pair to the
   right by ``s``;
2. right to left, moving only the left prism to the left by ``s``;

and each move scales both prisms of the pair by ``(ω^l)^(s/p_s)`` about their facet
centres. A prism's angle is a function of its position and width: it is recomputed from
the new offset ``Δx = x_pix - x`` (Eq. 5 inverted at the facet centre's height
``z_h + (w/2) tan|α|``), so its light still lands on its own pixel, with the disparity its
new position gives. The moves themselves need only positions, widths and the closed-form
reach, so α is evaluated once per iteration for each prism that changed, which is the
same as re-evaluating it after every move.

The step
--------
The paper writes ``s = max(0.48 p_s, δ)``. Read literally, every overlap of more than
half a pixel is removed in one move, all overlaps vanish in the first iteration and the
scaling ``(ω^l)^(δ/p_s)`` of deep overlaps is severe, while Fig. 9 of the paper shows the
overlaps and errors evolving over a hundred iterations. On the motorcycle example (400 px,
ω^l = 0.9, ``benchmarks/bench_design.py``) the literal max gives mean |e_i| / mean |e_d|
of 0.018 / 0.0006 against 0.015 / 0.0002 with the cap at S = 1, and 0.17 / 0.0076
against 0.084 / 0.0009 at S = 1.5 (0.33 / 0.023 against 0.17 / 0.0012 at S = 2): the
intensity error roughly doubles. We therefore read the "max" as a cap,
``s = min(step_cap p_s, δ)`` with ``step_cap = 0.48`` by default
(:attr:`~anaglyph_caustics.parameters.DesignParameters.step_cap`; a huge cap gives the
literal reading), which spreads the work over many small moves that propagate along the row.

The maximum angle
-----------------
A move never takes |α| past the maximum angle: it is clamped to the offsets the prism can
reach, ``|Δx| ≤ shift(a_max, w)``, and the scaling uses the move actually made. A prism
at the maximum angle that is scaled is pulled back into reach (both its edges still move
inwards, see :mod:`._kernels.relax`). Where neither prism of an overlapping pair can move
apart any more, both are scaled exactly enough to remove the overlap.

Termination
-----------
A row is done when no pair overlaps by more than ``tol`` (1e-12 m). After
``max_iterations`` iterations, the overlaps left are removed by exact scaling alone;
such rows are counted in :attr:`RelaxationHistory.forced_rows`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._kernels import relax as _kr
from .design_types import RelaxationHistory
from .errors import InputError

__all__ = [
    "RelaxationResult",
    "relax",
    "METHODS",
    "RELAXATION_OVERLAP_TOLERANCE",
    "ACCEPTED_OVERLAP_TOLERANCE",
    "overlaps_of_row",
]

#: The relaxation's goal: it stops a row when no two neighbours overlap by more than this,
#: metres (the default ``tol`` of :func:`relax`).
RELAXATION_OVERLAP_TOLERANCE = 1e-12
#: Largest overlap (m) between neighbours that the stages after the relaxation accept in a
#: finished design (the post-processing's final check, the geometry build). A nanometre: far
#: above the round-off of moving millimetre-wide prisms (~1e-16 m), far below what any
#: fabrication can resolve.
ACCEPTED_OVERLAP_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RelaxationResult:
    """Prisms after the relaxation.

    Attributes
    ----------
    prism_x, prism_width, alpha : ndarray of shape (H, W)
        Facet-centre position (m), facet width (m), signed angle (rad); NaN, 0, NaN where
        inactive.
    history : RelaxationHistory
        Overlaps and mean errors per iteration.
    """

    prism_x: np.ndarray
    prism_width: np.ndarray
    alpha: np.ndarray
    history: RelaxationHistory


def _paper(
    x0,
    w0,
    alpha0,
    pixel_x,
    active,
    intensity,
    target,
    *,
    quantity,
    target_scale,
    overall_intensity,
    pixel_size,
    screen_distance,
    n_cyan,
    n_red,
    n_mean,
    max_angle,
    error_balance,
    step_cap,
    max_iterations,
    tol,
):
    x, w, a, h_o, h_ei, h_ed, rows_iter, forced = _kr.relax_rows(
        x0,
        w0,
        alpha0,
        pixel_x,
        active,
        intensity,
        target,
        int(quantity),
        float(target_scale),
        float(overall_intensity),
        float(pixel_size),
        float(screen_distance),
        float(n_cyan),
        float(n_red),
        float(n_mean),
        float(max_angle),
        float(error_balance),
        float(step_cap) * float(pixel_size),
        float(tol),
        int(max_iterations),
    )
    hist = RelaxationHistory(
        overlaps=h_o,
        intensity_error_mean=h_ei,
        disparity_error_mean=h_ed,
        rows_iterations=rows_iter,
        forced_rows=int(forced.sum()),
    )
    return RelaxationResult(prism_x=x, prism_width=w, alpha=a, history=hist)


#: Relaxation methods by name (only the paper's for now).
METHODS = {"paper": _paper}


def relax(
    prism_x,
    prism_width,
    alpha,
    pixel_x,
    active,
    intensity,
    target,
    *,
    quantity,
    target_scale,
    overall_intensity,
    pixel_size,
    screen_distance,
    n_cyan,
    n_red,
    n_mean,
    max_angle,
    error_balance,
    step_cap=0.48,
    max_iterations=20000,
    tol=RELAXATION_OVERLAP_TOLERANCE,
    method="paper",
) -> RelaxationResult:
    """Relax the prisms of every row until no two overlap (Algorithm A1, lines 5-10).

    Parameters
    ----------
    prism_x, prism_width, alpha : ndarray of shape (H, W)
        Initial facet-centre positions (m), facet widths (m), signed angles (rad).
    pixel_x : ndarray of shape (W,) or (H, W)
        Where each prism's light is aimed on the screen, metres: the pixel-column
        centres, or one aim point per prism (a traced refinement's, see
        :mod:`anaglyph_caustics.refine`). The offset ``Δx = x_aim - x`` of Eq. 5 is taken
        from it.
    active : ndarray of shape (H, W), bool
        Pixels that have a prism.
    intensity : ndarray of shape (H, W)
        Target intensity I in (0, 1] where active (Eq. 10).
    target : ndarray of shape (H, W)
        Target of the disparity error: disparity D (m) or, with ``quantity="parallax"``,
        parallax motion per unit Δz.
    quantity : {"disparity", "parallax"}
        What ``target`` is.
    target_scale : float
        max|target| over the image, the normaliser of Eq. 11.
    overall_intensity : float
        S (Eq. 7).
    pixel_size, screen_distance : float
        p_s and z_h, metres.
    n_cyan, n_red, n_mean : float
        Refractive indices at λ_cyan, λ_red, λ_∅.
    max_angle : float
        Largest |α|, radians.
    error_balance : float
        ω^l in (0, 1).
    step_cap : float
        Largest move per step, in pixels.
    max_iterations : int
        Iterations after which overlaps left are removed by scaling alone.
    tol : float
        Overlap tolerance, metres.
    method : str
        Key of :data:`METHODS`.

    Returns
    -------
    RelaxationResult
    """
    if method not in METHODS:
        raise InputError(
            f"relaxation method {method!r} is unknown; use one of {', '.join(METHODS)}"
        )
    if quantity not in ("disparity", "parallax"):
        raise InputError(f"error quantity {quantity!r} is unknown; use 'disparity' or 'parallax'")
    if not 0.0 < error_balance < 1.0:
        raise InputError(
            f"error balance ω^l must lie strictly between 0 and 1, got {error_balance}"
        )
    active = np.ascontiguousarray(active, dtype=bool)
    arrays = [
        np.ascontiguousarray(a, dtype=float)
        for a in (prism_x, prism_width, alpha, intensity, target)
    ]
    shape = active.shape
    for a in arrays:
        if a.shape != shape:
            raise InputError(
                f"relaxation arrays have shapes {a.shape} and {shape}; give equal shapes"
            )
    pixel_x = np.asarray(pixel_x, dtype=float)
    if pixel_x.shape not in ((shape[1],), shape):
        raise InputError(f"pixel_x has shape {pixel_x.shape}, expected ({shape[1]},) or {shape}")
    if np.any(~np.isfinite(np.broadcast_to(pixel_x, shape)[active])):
        raise InputError("an active prism has a non-finite aim point; check pixel_x")
    # the kernels take one aim point per prism
    pixel_x = np.ascontiguousarray(np.broadcast_to(pixel_x, shape))
    x0, w0, a0, it, tq = arrays
    if np.any(~np.isfinite(x0[active])) or np.any(~np.isfinite(a0[active])):
        raise InputError(
            "an active prism has a non-finite position or angle; check the initial prisms"
        )
    if np.any(it[active] <= 0):
        raise InputError("an active prism has zero target intensity; mark it inactive")
    q = _kr.TARGET_PARALLAX if quantity == "parallax" else _kr.TARGET_DISPARITY
    scale = float(target_scale) if target_scale > 0 else 1.0
    return METHODS[method](
        x0,
        w0,
        a0,
        pixel_x,
        active,
        it,
        tq,
        quantity=q,
        target_scale=scale,
        overall_intensity=overall_intensity,
        pixel_size=pixel_size,
        screen_distance=screen_distance,
        n_cyan=n_cyan,
        n_red=n_red,
        n_mean=n_mean,
        max_angle=max_angle,
        error_balance=error_balance,
        step_cap=step_cap,
        max_iterations=max_iterations,
        tol=tol,
    )


def overlaps_of_row(prism_x, prism_width, active_row):
    """Overlaps δ of the neighbours of one row, sorted by position (m), shape (n - 1,).

    Parameters
    ----------
    prism_x, prism_width : ndarray of shape (W,)
        Positions and widths of one row, metres.
    active_row : ndarray of shape (W,), bool
    """
    x = np.asarray(prism_x)[active_row]
    w = np.asarray(prism_width)[active_row]
    o = np.argsort(x, kind="stable")
    x, w = x[o], w[o]
    return (x[:-1] + w[:-1] / 2) - (x[1:] - w[1:] / 2)
