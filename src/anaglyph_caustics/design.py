"""The lens design: one prism per pixel, initialised and relaxed (paper §3, §3.1, §4).

Pipeline (Algorithm A1, lines 3-10):

1. **Initial prisms** (line 4). For every pixel with a target intensity I > 0:

   * the angle α from the target disparity D by Eqs. 1-4 (mode ``anaglyph``), from the
     target parallax motion by the corrected Eq. 9 (mode ``parallax``, §3.1), or the blend
     ``(1 - b) α_anaglyph + b α_parallax`` (mode ``blend``, §3.1, b = ``blend_weight``);
   * the facet width from Eq. 7 solved for w: ``w = I S p_s / c_t(α)``, with c_t the
     Fresnel transmission of Eq. 8 at the mean wavelength. The disparity of a facet depends
     on w (its centre lies at ``z_h + (w/2) tan|α|``, Fig. 8a) and c_t depends on α, so
     α and w are iterated to a fixed point (three or four iterations reach 1e-15);
   * the offset of the light from the prism, Δx of Eq. 5, and the prism position
     ``x = x_pix - Δx`` (``x_pix`` the pixel centre, or the targets' per-prism aim point
     ``landing_x`` where a traced refinement has set one).

2. **Relaxation** (lines 5-10, :mod:`anaglyph_caustics.relaxation`).

3. **Designed image and errors.** ``I_o = w c_t / (S p_s)`` (Eq. 7), D_o by Eqs. 1-4 at the
   facet centre's height and the parallax motion of §3.1. The local intensity error is
   Eq. 10, ``e_i = 1 - I_o / I``. The printed Eq. 11, ``(D_o/D) / max|D|``, is garbled (a
   ratio, not an error, and undefined at D = 0); we use the error relative to the largest
   target magnitude, ``e_d = (D_o - D) / max|D|``. In ``parallax`` mode it is computed on
   the parallax motion, ``(P_o - P) / max|P|``; in ``blend`` mode on the disparity (so it
   includes the blend's own departure from D). If the target is zero everywhere, the
   normaliser is the largest magnitude reachable at the maximum angle.

Targets kept in the design: in ``anaglyph`` mode ``target_parallax`` is the parallax the
initial angles give; in ``parallax`` mode ``target_disparity`` is the disparity the
initial prisms give; in ``blend`` mode both are the inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._kernels import prism as _kp
from ._kernels import relax as _kr
from .design_types import LensDesign
from .errors import InputError
from .parameters import DesignParameters
from .relaxation import relax

__all__ = [
    "design",
    "design_from_targets",
    "relax_again",
    "StoredTargets",
    "disparity_error_normaliser",
    "disparity_error_reference",
]

_MODE_CODE = {
    "anaglyph": _kr.TARGET_DISPARITY,
    "parallax": _kr.TARGET_PARALLAX,
    "blend": _kr.TARGET_BLEND,
    # rotation (§3.1): the targets hold the parallax motion of the angle that gives the
    # wanted tilt motion, so the parallax machinery keeps that angle (targets.py)
    "rotation": _kr.TARGET_PARALLAX,
}


@dataclass(frozen=True)
class StoredTargets:
    """Physical targets, with the fields of ``targets.PhysicalTargets``.

    Used by :func:`relax_again` to feed the targets stored in a design back in.

    Attributes
    ----------
    intensity : ndarray of shape (H, W)
        In [0, 1].
    disparity : ndarray of shape (H, W)
        Metres.
    parallax : ndarray of shape (H, W)
        Per unit change of screen distance.
    scale : dict
        How the input cue was mapped (kept as is).
    landing_x : ndarray of shape (H, W), optional
        Where each prism's mean centre ray is aimed on the screen, metres (the offset
        Δx of Eq. 5 is taken from it); ``None``: the pixel centres. A traced refinement
        (:mod:`anaglyph_caustics.refine`) sets it so that the delivered light's centroid
        lands on the pixel centre.
    """

    intensity: np.ndarray
    disparity: np.ndarray
    parallax: np.ndarray
    scale: dict = field(default_factory=dict)
    landing_x: np.ndarray | None = None


def _field(targets, name, shape=None):
    try:
        a = np.asarray(getattr(targets, name), dtype=float)
    except AttributeError as exc:
        raise InputError(
            f"the targets have no {name!r} field; build them with targets.physical_targets"
        ) from exc
    if a.ndim != 2:
        raise InputError(f"target {name} must be a 2-D image, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise InputError(
            f"target {name} has shape {a.shape} but the intensity has {shape}; "
            "give images of one size"
        )
    return np.ascontiguousarray(a)


def _unreachable_message(bad, params, n_c, n_r, widths):
    rows, cols = np.nonzero(bad)
    first = ", ".join(f"({r}, {c})" for r, c in zip(rows[:5], cols[:5], strict=True))
    a_max = params.max_angle
    z_h = params.setup.screen_distance
    if params.mode in ("parallax", "rotation"):
        reach = _kp.parallax_mag(a_max, n_c, n_r)
        rng = f"|parallax| <= {reach:.6g} per unit screen distance"
    else:
        reach = _kp.disparity_mag(
            a_max, float(np.max(widths)) if widths.size else 0.0, z_h, n_c, n_r
        )
        rng = f"|disparity| <= {reach * 1e3:.4g} mm"
    return (
        f"{rows.size} pixels need an angle above the maximum {math.degrees(a_max):.2f}° "
        f"(first (row, col): {first}); the reachable range is {rng}: lower the target range "
        "or ask targets.physical_targets to rescale"
    )


def disparity_error_normaliser(target, active, quantity: str, *, max_angle: float,
                               screen_distance: float, n_cyan: float, n_red: float) -> float:
    """Return the normaliser of the disparity error e_d (Eq. 11 as corrected), max|target|.

    Parameters
    ----------
    target : ndarray of shape (H, W)
        Target disparity (metres) or parallax motion (dimensionless), per ``quantity``.
    active : ndarray of bool, shape (H, W)
        Pixels with a prism; the maximum is taken over these.
    quantity : {"disparity", "parallax"}
        What ``target`` holds.
    max_angle : float
        α_max, radians.
    screen_distance : float
        z_h, metres.
    n_cyan, n_red : float
        Refractive indices at the two filters' wavelengths.

    Returns
    -------
    float
        ``max|target|`` over the active pixels; where the target is zero everywhere (or no
        pixel is active), the largest magnitude reachable at the maximum angle (Eqs. 1-4 for
        disparity, §3.1 for parallax), so that e_d stays a finite fraction.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.array([[0.002, -0.004, 0.009]])
    >>> disparity_error_normaliser(t, t != 0.009, "disparity", max_angle=0.6,
    ...                            screen_distance=1.0, n_cyan=1.49, n_red=1.48)
    0.004
    """
    act = np.asarray(active, bool)
    a = np.abs(np.asarray(target, float)[act])
    q = float(a.max()) if a.size else 0.0
    if q > 0.0:
        return q
    if quantity == "parallax":
        return float(_kp.parallax_mag(max_angle, n_cyan, n_red))
    return float(_kp.disparity_mag(max_angle, 0.0, screen_distance, n_cyan, n_red))


def disparity_error_reference(design: LensDesign):
    """Return what a design's disparity error e_d is measured against (Eq. 11, corrected).

    Parameters
    ----------
    design : LensDesign

    Returns
    -------
    quantity : {"disparity", "parallax"}
        The quantity e_d is computed on (parallax in the ``parallax`` and ``rotation``
        modes).
    target : ndarray of shape (H, W)
        The design's target of that quantity.
    normaliser : float
        As recorded in ``design.disparity_scale`` by :func:`design_from_targets`; computed
        by :func:`disparity_error_normaliser` for a design that lacks the record.
    """
    p = design.params
    scale = design.disparity_scale or {}
    quantity = scale.get("disparity_error_quantity",
                         "parallax" if p.mode in ("parallax", "rotation") else "disparity")
    target = np.asarray(
        design.target_parallax if quantity == "parallax" else design.target_disparity, float)
    norm = scale.get("disparity_error_normaliser")
    if norm is None or not norm > 0:
        norm = disparity_error_normaliser(
            target, design.active, quantity, max_angle=float(p.max_angle),
            screen_distance=float(p.setup.screen_distance), n_cyan=float(design.n_cyan),
            n_red=float(design.n_red))
    return quantity, target, float(norm)


def design_from_targets(targets, params: DesignParameters) -> LensDesign:
    """Design the lens for physical targets (Algorithm A1, lines 3-10).

    Parameters
    ----------
    targets : PhysicalTargets
        Object with ``intensity`` (H, W) in [0, 1], ``disparity`` (H, W) in metres,
        ``parallax`` (H, W) per unit Δz, and ``scale`` (dict), as made by
        ``targets.physical_targets``.
    params : DesignParameters

    Returns
    -------
    LensDesign

    Raises
    ------
    InputError
        For malformed targets, or targets that need |α| above ``params.max_angle`` (the
        message gives how many pixels, the first few (row, col) and the reachable range).
    """
    if not isinstance(params, DesignParameters):
        raise InputError("params must be a DesignParameters; build one with DesignParameters(...)")
    inten = _field(targets, "intensity")
    shape = inten.shape
    if shape[0] < 1 or shape[1] < 1:
        raise InputError(f"the intensity image is empty (shape {shape}); give at least one pixel")
    D = _field(targets, "disparity", shape)
    P = _field(targets, "parallax", shape)
    if not np.all(np.isfinite(inten)) or inten.min() < 0.0 or inten.max() > 1.0:
        raise InputError("target intensity must be finite and in [0, 1]; normalise the image first")
    active = inten > 0.0
    for name, a in (("disparity", D), ("parallax", P)):
        if not np.all(np.isfinite(a[active])):
            raise InputError(
                f"target {name} has NaN or infinite values at lit pixels; fill them first"
            )
    scale_info = dict(getattr(targets, "scale", {}) or {})

    setup = params.setup
    n_c, n_r, n_m = params.indices
    p_s = setup.pixel_size
    z_h = setup.screen_distance
    a_max = params.max_angle
    S = params.overall_intensity
    pixel_x, pixel_y = setup.pixel_centres(shape)
    mode = _MODE_CODE[params.mode]
    Dz = np.where(active, D, 0.0)
    Pz = np.where(active, P, 0.0)
    # the aim point of each prism's light: the pixel centre unless the targets hold one
    landing = getattr(targets, "landing_x", None)
    if landing is not None:
        landing = _field(targets, "landing_x", shape)
        if not np.all(np.isfinite(landing[active])):
            raise InputError("the landing aims have NaN or infinite values at lit pixels")
        aim_x = np.ascontiguousarray(np.where(active, landing, pixel_x[None, :]))
    else:
        aim_x = np.ascontiguousarray(np.broadcast_to(pixel_x, shape))

    alpha0, w0, x0 = _kr.init_prisms(
        inten, Dz, Pz, aim_x, mode, float(params.blend_weight), S, p_s, z_h, n_c, n_r, n_m, a_max
    )
    bad = active & np.isnan(alpha0)
    if bad.any():
        raise InputError(_unreachable_message(bad, params, n_c, n_r, w0[active]))

    i0, d0, p0 = _kr.evaluate_prisms(alpha0, w0, active, S, p_s, z_h, n_c, n_r, n_m)
    if params.mode == "anaglyph":
        t_disp, t_par = Dz, np.where(active, p0, 0.0)
    elif params.mode in ("parallax", "rotation"):
        t_disp, t_par = np.where(active, d0, 0.0), Pz
    else:
        t_disp, t_par = Dz, Pz
    if params.mode in ("parallax", "rotation"):
        err_target, quantity = t_par, "parallax"
    else:
        err_target, quantity = t_disp, "disparity"
    q_scale = disparity_error_normaliser(err_target, active, quantity, max_angle=a_max,
                                         screen_distance=z_h, n_cyan=n_c, n_red=n_r)

    res = relax(
        x0,
        w0,
        alpha0,
        aim_x,
        active,
        np.where(active, inten, 1.0),
        err_target,
        quantity=quantity,
        target_scale=q_scale,
        overall_intensity=S,
        pixel_size=p_s,
        screen_distance=z_h,
        n_cyan=n_c,
        n_red=n_r,
        n_mean=n_m,
        max_angle=a_max,
        error_balance=params.error_balance,
        step_cap=params.step_cap,
        max_iterations=int(params.max_iterations),
    )
    i_o, d_o, p_o = _kr.evaluate_prisms(
        res.alpha, res.prism_width, active, S, p_s, z_h, n_c, n_r, n_m
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        e_i = np.where(active, 1.0 - i_o / np.where(active, inten, 1.0), 0.0)
    q_o = p_o if quantity == "parallax" else d_o
    e_d = np.where(active, (q_o - err_target) / q_scale, 0.0)
    scale_info.setdefault("mode", params.mode)
    scale_info["disparity_error_quantity"] = quantity
    scale_info["disparity_error_normaliser"] = q_scale

    return LensDesign(
        params=params,
        n_cyan=n_c,
        n_red=n_r,
        n_mean=n_m,
        pixel_x=pixel_x,
        pixel_y=pixel_y,
        target_intensity=inten,
        target_disparity=t_disp,
        target_parallax=t_par,
        active=active,
        alpha=res.alpha,
        prism_x=res.prism_x,
        prism_width=res.prism_width,
        designed_intensity=i_o,
        designed_disparity=d_o,
        designed_parallax=p_o,
        intensity_error=e_i,
        disparity_error=e_d,
        initial_prism_x=x0,
        initial_prism_width=w0,
        initial_alpha=alpha0,
        history=res.history,
        disparity_scale=scale_info,
        landing_x=None if landing is None else aim_x,
    )


def design(
    intensity, cue, params: DesignParameters | None = None, *, cue_kind="disparity"
) -> LensDesign:
    """Design a lens from an intensity image and a depth cue image.

    Parameters
    ----------
    intensity : ndarray of shape (H, W)
        Intensity in [0, 1].
    cue : ndarray of shape (H, W)
        Disparity (or parallax, see ``cue_kind``) in the input's own unit; mapped onto the
        physical range by ``targets.physical_targets``.
    params : DesignParameters, optional
        Defaults to ``DesignParameters()``.
    cue_kind : str
        Passed to ``targets.physical_targets``.

    Returns
    -------
    LensDesign
        With ``params.occlusion == "background"`` its targets have 2H rows (each image
        row and its background layer, :func:`targets.with_background_layer`) and its
        ``params`` the halved row height.
    """
    from . import targets as _targets

    params = DesignParameters() if params is None else params
    t = _targets.physical_targets(intensity, cue, params, cue_kind=cue_kind)
    if params.occlusion == "background":  # §6.3: two lens rows per image row
        t, params = _targets.with_background_layer(t, params)
    return design_from_targets(t, params)


def relax_again(design: LensDesign, *, overall_intensity=None, error_balance=None) -> LensDesign:
    """Re-run initialisation and relaxation with another S and/or ω^l.

    Reuses the targets stored in ``design`` (for the mode's own target; see the module
    docstring), so no image is read or mapped again.

    Parameters
    ----------
    design : LensDesign
    overall_intensity : float, optional
        New S (Eq. 7).
    error_balance : float, optional
        New ω^l.

    Returns
    -------
    LensDesign
    """
    changes = {}
    if overall_intensity is not None:
        changes["overall_intensity"] = overall_intensity
    if error_balance is not None:
        changes["error_balance"] = error_balance
    params = design.params.replace(**changes) if changes else design.params
    scale = {
        k: v
        for k, v in design.disparity_scale.items()
        if k not in ("disparity_error_quantity", "disparity_error_normaliser")
    }
    t = StoredTargets(
        design.target_intensity, design.target_disparity, design.target_parallax, scale
    )
    return design_from_targets(t, params)
