"""From input images to physical targets on the screen (paper §3, §3.1, §6.1).

:func:`physical_targets` turns an intensity image and a depth cue (a disparity, depth or
parallax image in any unit) into the per-pixel targets of the lens design: the intensity
I(u, v) in [0, 1], the disparity D(u, v) in metres on the screen, and the parallax motion
per unit change of the screen distance (dimensionless).

The mapping
-----------
1. **Depth fraction.** Over the *active* pixels (intensity > 0, the pixels that get a
   prism) the cue is normalised to a depth fraction f in [0, 1], 0 = nearest, 1 =
   farthest:

   * ``"disparity"`` and ``"parallax"``: larger value = nearer (as Middlebury),
     ``f = (v_max - v) / (v_max - v_min)``;
   * ``"depth"``: larger value = farther; depth must be > 0 and is first turned into a
     disparity ``q = 1/depth`` (stereo disparity is proportional to inverse depth), then
     ``f = (q_max - q) / (q_max - q_min)``.

   A constant cue has no depth: f = ``screen_depth`` everywhere, i.e. everything lies on
   the screen plane with zero disparity (not an error). Inactive pixels are mapped the
   same way and clipped to [0, 1] (they get no prism; their values are informational).
2. **Disparity.** ``d = k (f - s)`` with ``s = params.screen_depth`` and
   ``k = D_max / max(s, 1 - s)``, so that the largest |d| over the active pixels is
   D_max and the point at depth fraction s lies on the screen. Sign (see
   :mod:`anaglyph_caustics.optics`): nearer than the screen gives d < 0 (crossed
   disparity; red filter over the left eye), farther gives d > 0.
3. **D_max**, in this order: ``params.max_disparity`` (metres); else
   ``params.max_disparity_fraction · d_tm`` with d_tm of Eq. 6 at z_h
   (:func:`~anaglyph_caustics.optics.max_theoretical_disparity`); else the widest range
   the maximum angle allows, ``d(α_max)`` of Eqs. 1-4 at facet width 0
   (:func:`~anaglyph_caustics.optics.disparity`), ≈ 0.13 d_tm in PMMA at 40°. A facet
   of width w > 0 sits higher (z = z_h + w tan α / 2) and reaches slightly more, so the
   width-0 value is the conservative reachable maximum. A requested D_max above it is an
   error (the message lists the reachable range and the offending pixels) unless
   ``params.rescale``, which shrinks D_max to the reachable value.
4. **Parallax motion** (§3.1, corrected Eq. 9). ``m = k_m (f - s)`` with
   ``k_m = M_max / max(s, 1 - s)`` and ``M_max = m(α_D)``, the parallax motion of the
   angle α_D that gives D_max (:func:`~anaglyph_caustics.optics.alpha_for_disparity`,
   :func:`~anaglyph_caustics.optics.parallax_motion`). With the default D_max,
   α_D = ``params.max_angle``, so M_max = m(α_max). Tying M_max to D_max makes the
   extreme pixels of both targets need the same angle, so that blending the anaglyph
   and parallax angles (§3.1) stays inside the maximum angle and a smaller requested
   depth range shrinks both effects alike. In ``parallax`` mode m is the design target,
   in ``anaglyph`` mode it is informational, in ``blend`` mode both are used.
5. **Remedies of §6.3** (:mod:`anaglyph_caustics.remedies`), each off by default: added
   texture on flat areas (``params.texture``, before step 1, in linear light), a
   compressive depth mapping of f (``params.depth_mapping``, between steps 1 and 2) and
   the occlusion offset that moves every pixel by a d / 2 along x (``params.occlusion``,
   after step 4). The other occlusion fix, a layer of background pixels, changes the
   lens's rows and is :func:`with_background_layer`, applied to these targets by
   :func:`anaglyph_caustics.design.design`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import optics
from ._choices import CUE_KINDS, check_cue_kind
from .errors import InputError
from .parameters import DesignParameters

__all__ = ["CUE_KINDS", "PhysicalTargets", "physical_targets", "depth_fraction",
           "with_background_layer"]



@dataclass(frozen=True)
class PhysicalTargets:
    """Per-pixel design targets of one image.

    Attributes
    ----------
    intensity : ndarray of shape (H, W), float64
        Target intensity I(u, v) in [0, 1]; 0 = no prism.
    disparity : ndarray of shape (H, W), float64
        Target disparity D(u, v) on the screen, metres (d < 0 in front of the screen).
    parallax : ndarray of shape (H, W), float64
        Target parallax motion per unit change of screen distance (dimensionless, same
        sign as the disparity).
    scale : dict
        JSON-ready record of the mapping (see :func:`physical_targets`).
    depth_fraction : ndarray of shape (H, W), float64, optional
        f in [0, 1] (0 = nearest, 1 = farthest) that both targets are linear in.
    """

    intensity: np.ndarray
    disparity: np.ndarray
    parallax: np.ndarray
    scale: dict = field(default_factory=dict)
    depth_fraction: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.intensity.shape

    @property
    def active(self) -> np.ndarray:
        """Pixels that get a prism (intensity > 0), bool (H, W)."""
        return self.intensity > 0

    def to_dict(self) -> dict:
        """JSON-ready summary: the shape and the mapping (no per-pixel arrays)."""
        return {"shape": list(self.shape), **self.scale}


def _as_image(a, name) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} image is not numeric; give an (H, W) array of numbers") from None
    if arr.ndim != 2:
        raise InputError(
            f"{name} image must be 2-D (H, W), got shape {arr.shape}; convert it to one channel"
        )
    if arr.size == 0:
        raise InputError(f"{name} image has no pixels (shape {arr.shape}); give a non-empty image")
    return arr


def _check_finite(arr, name):
    nan = np.isnan(arr)
    inf = np.isinf(arr)
    if nan.any() or inf.any():
        r, c = np.unravel_index(int(np.argmax(nan | inf)), arr.shape)
        fix = (
            "fill invalid pixels first (inputs.fill_invalid)"
            if name == "cue"
            else "give finite intensities in [0, 1]"
        )
        raise InputError(
            f"{name} image has {int(nan.sum())} NaN and {int(inf.sum())} infinite values, "
            "the first "
            f"at (row {r}, col {c}); {fix}"
        )


def _pixels(mask, limit=5) -> str:
    rc = np.argwhere(mask)[:limit]
    return ", ".join(f"({int(r)}, {int(c)})" for r, c in rc)


def depth_fraction(cue, active, *, cue_kind: str = "disparity", screen_depth: float = 0.5):
    """Normalise a cue to the depth fraction f in [0, 1] (0 nearest, 1 farthest).

    Parameters
    ----------
    cue : ndarray of shape (H, W)
        Finite cue values, any unit.
    active : ndarray of shape (H, W), bool
        Pixels whose range defines the normalisation (at least one).
    cue_kind : {"disparity", "depth", "parallax"}
        Larger = nearer for disparity and parallax; larger = farther for depth (which
        must be > 0 on the active pixels and is converted to 1/depth).
    screen_depth : float
        f of every pixel when the cue is constant over the active pixels.

    Returns
    -------
    f : ndarray of shape (H, W)
        Depth fraction, clipped to [0, 1] (only inactive pixels can need clipping).
    info : dict
        ``input_min``, ``input_max`` (over active pixels, input units) and
        ``constant_cue``.
    """
    check_cue_kind(cue_kind)
    vals = cue[active]
    vmin, vmax = float(vals.min()), float(vals.max())
    if cue_kind == "depth":
        bad = active & (cue <= 0)
        if bad.any():
            raise InputError(
                f"depth cue has {int(bad.sum())} values ≤ 0 on lit pixels, the first at "
                f"{_pixels(bad, 1)}; depth must be > 0 "
                "(use cue kind 'disparity' for a disparity map)"
            )
        with np.errstate(divide="ignore"):
            q = np.where(cue > 0, 1.0 / np.where(cue > 0, cue, 1.0), 0.0)
    else:
        q = cue
    qa = q[active]
    qmin, qmax = float(qa.min()), float(qa.max())
    constant = not (qmax > qmin)
    if constant:
        f = np.full(cue.shape, float(screen_depth))
    else:
        f = np.clip((qmax - q) / (qmax - qmin), 0.0, 1.0)
    return f, {"input_min": vmin, "input_max": vmax, "constant_cue": constant}


def physical_targets(intensity, cue, params: DesignParameters, *, cue_kind: str = "disparity"):
    """Map an intensity image and a depth cue onto physical targets (see module notes).

    Parameters
    ----------
    intensity : array_like of shape (H, W)
        Target intensity in [0, 1]; pixels at 0 get no prism.
    cue : array_like of shape (H, W)
        Disparity, depth or parallax, any unit, finite (fill Middlebury's invalid pixels
        first, :func:`anaglyph_caustics.inputs.fill_invalid`).
    params : DesignParameters
        Uses ``material``, ``glasses``, ``setup.screen_distance`` (z_h), ``max_angle``,
        ``max_disparity``, ``max_disparity_fraction``, ``screen_depth``, ``rescale``.
    cue_kind : {"disparity", "depth", "parallax"}
        How to read the cue: larger = nearer for disparity and parallax, larger =
        farther for depth.

    Returns
    -------
    PhysicalTargets
        ``disparity`` d = k (f - s), k = D_max / max(s, 1 - s) (metres, Eqs. 1-4 sign
        convention), ``parallax`` m = k_m (f - s) (§3.1), and ``scale`` with keys
        ``cue_kind``, ``input_min``, ``input_max``, ``constant_cue``, ``active_pixels``,
        ``screen_depth``, ``max_disparity_m`` (D_max used), ``max_disparity_fraction_of_dtm``,
        ``requested_max_disparity_m``, ``max_disparity_source``, ``d_tm_m``,
        ``reachable_max_disparity_m``, ``reachable_fraction_of_dtm``, ``rescaled``,
        ``max_parallax`` (M_max), ``alpha_at_max_rad``, ``max_angle_rad``,
        ``screen_distance_m``, ``mapping``.

    Raises
    ------
    InputError
        Shapes that differ, NaN or infinite values, intensity outside [0, 1], an
        intensity that is 0 everywhere, an unknown cue kind, depth ≤ 0, or a requested
        D_max beyond what ``max_angle`` reaches (unless ``params.rescale``).
    """
    if not isinstance(params, DesignParameters):
        raise InputError(
            f"params must be DesignParameters, got {type(params).__name__}; build one with "
            "anaglyph_caustics.parameters.DesignParameters(...)"
        )
    check_cue_kind(cue_kind)
    inten = _as_image(intensity, "intensity")
    cue = _as_image(cue, "cue")
    if inten.shape != cue.shape:
        raise InputError(
            f"intensity image is {inten.shape[0]} × {inten.shape[1]} (H × W) but the cue is "
            f"{cue.shape[0]} × {cue.shape[1]}; resize one so that both have the same size"
        )
    _check_finite(inten, "intensity")
    _check_finite(cue, "cue")
    if inten.min() < 0 or inten.max() > 1:
        bad = (inten < 0) | (inten > 1)
        raise InputError(
            f"intensity has {int(bad.sum())} values outside [0, 1] (range {inten.min():.4g} to "
            f"{inten.max():.4g}), the first at {_pixels(bad, 1)}; scale it to [0, 1]"
        )
    if params.intensity_encoding == "srgb":
        # a photograph's sRGB values → linear light (IEC 61966-2-1), so that the caustic's
        # irradiance looks on the wall as the photograph does on a screen
        inten = np.where(inten <= 0.04045, inten / 12.92, ((inten + 0.055) / 1.055) ** 2.4)
    active = inten > 0
    if not active.any():
        raise InputError(
            "intensity is 0 everywhere, so no pixel gets a prism; give an image with light in it"
        )
    from . import remedies

    if params.texture > 0:  # §6.3: high frequencies on flat areas, in linear light
        inten = remedies.add_texture(inten, params.texture, seed=params.texture_seed)

    s = float(params.screen_depth)
    f, info = depth_fraction(cue, active, cue_kind=cue_kind, screen_depth=s)
    if params.depth_mapping != "linear" and not info["constant_cue"]:  # §6.3 compression
        f = remedies.map_depth(f, method=params.depth_mapping, strength=params.depth_strength,
                               screen_depth=s)

    n_c, n_r, _ = params.indices
    z_h = float(params.setup.screen_distance)
    a_max = float(params.max_angle)
    d_tm = float(optics.max_theoretical_disparity(n_c, n_r, z_h))
    reachable = float(optics.disparity(a_max, n_c, n_r, z_h, 0.0))
    if params.max_disparity is not None:
        requested, source = float(params.max_disparity), "max_disparity"
    elif params.max_disparity_fraction is not None:
        requested, source = float(params.max_disparity_fraction) * d_tm, "max_disparity_fraction"
    else:
        requested, source = reachable, "max_angle"

    half = max(s, 1.0 - s)
    d_max = requested
    rescaled = False
    if requested > reachable * (1.0 + 1e-12):
        d_try = requested / half * (f - s)
        over = active & (np.abs(d_try) > reachable * (1.0 + 1e-12))
        if over.any():
            if not params.rescale:
                raise InputError(
                    f"requested largest disparity {requested * 1e3:.3f} mm "
                    f"({requested / d_tm:.3f} d_tm) is beyond the {reachable * 1e3:.3f} mm "
                    f"({reachable / d_tm:.3f} d_tm) that α ≤ {math.degrees(a_max):.1f}° reaches at "
                    f"z_h = {z_h * 1e3:.0f} mm: {int(over.sum())} pixels exceed it, first "
                    f"{_pixels(over)}; lower the maximum disparity or allow rescaling "
                    "(--rescale, DesignParameters(rescale=True))"
                )
            d_max = reachable
            rescaled = True

    k = d_max / half
    disparity = k * (f - s)
    if d_max >= reachable:
        alpha_d = a_max
    else:
        alpha_d = float(optics.alpha_for_disparity(d_max, n_c, n_r, z_h, 0.0, a_max))
    m_max = float(optics.parallax_motion(alpha_d, n_c, n_r))
    parallax = (m_max / half) * (f - s)
    rotation = {}
    if params.mode == "rotation":
        # §3.1, rotation: the pixel's motion per radian of tilt is z r(α) (optics.rotation_
        # parallax); r runs from 1 (α = 0, the farthest pixels) to r(α_D) (the nearest), one
        # sign of α only, as r is even in α. The parallax target is that angle's Eq. 9
        # motion, so the design keeps the angle.
        r_max = float(optics.rotation_parallax(alpha_d, n_c, n_r))
        r_t = 1.0 + (r_max - 1.0) * (1.0 - f)
        a_rot = optics.alpha_for_rotation(np.clip(r_t, 1.0, r_max), n_c, n_r, alpha_d)
        parallax = np.asarray(optics.parallax_motion(a_rot, n_c, n_r), dtype=float)
        rotation = {"rotation_max": r_max, "tilt_limit_rad": float(optics.tilt_limit(alpha_d, n_c)),
                    "rotation_mapping": "r = 1 + (rotation_max - 1) (1 - f): motion per radian "
                                        "of tilt / height; α ≥ 0"}
    if info["constant_cue"]:
        disparity = np.zeros_like(f)
        parallax = np.zeros_like(f)
    occlusion_holes = 0
    if params.occlusion == "offset" and not info["constant_cue"]:
        # §6.3: move each pixel by a d / 2 along x, near parts (d < 0) to the left
        shift = params.occlusion_amount * disparity / (2.0 * params.setup.pixel_size)
        (_, inten, disparity, parallax, f), holes = remedies.offset_occlusions(
            shift, -disparity, inten, disparity, parallax, f)
        occlusion_holes = int(holes.sum())
        active = inten > 0

    scale = {
        "cue_kind": cue_kind,
        "input_min": info["input_min"],
        "input_max": info["input_max"],
        "constant_cue": bool(info["constant_cue"]),
        "active_pixels": int(active.sum()),
        "screen_depth": s,
        "max_disparity_m": d_max,
        "max_disparity_fraction_of_dtm": d_max / d_tm,
        "requested_max_disparity_m": requested,
        "max_disparity_source": source,
        "d_tm_m": d_tm,
        "reachable_max_disparity_m": reachable,
        "reachable_fraction_of_dtm": reachable / d_tm,
        "rescaled": rescaled,
        "max_parallax": m_max,
        "alpha_at_max_rad": float(alpha_d),
        "max_angle_rad": a_max,
        "screen_distance_m": z_h,
        "depth_mapping": params.depth_mapping,
        "depth_strength": float(params.depth_strength),
        "occlusion": params.occlusion,
        "occlusion_amount": float(params.occlusion_amount),
        "occlusion_filled_pixels": occlusion_holes,
        "texture": float(params.texture),
        **rotation,
        "mapping": (
            "f = depth fraction over lit pixels (0 nearest, 1 farthest; depth cue via 1/depth), "
            "then the depth mapping (remedies.map_depth); "
            "disparity = max_disparity_m / max(s, 1-s) * (f - s), "
            "parallax = max_parallax / max(s, 1-s) * (f - s), s = screen_depth; "
            "negative = in front of the screen"
        ),
    }
    return PhysicalTargets(
        intensity=np.ascontiguousarray(inten),
        disparity=np.ascontiguousarray(disparity),
        parallax=np.ascontiguousarray(parallax),
        scale=scale,
        depth_fraction=np.ascontiguousarray(f),
    )


def with_background_layer(targets: PhysicalTargets, params: DesignParameters):
    """Add §6.3's separate layer of background pixels: two prism rows per image row.

    "Another option is to use further pixels on a separate layer to add some background
    pixels" (§6.3). Every image row r becomes the lens rows 2r (the image, unchanged)
    and 2r + 1 (the layer: the background pixels of
    :func:`anaglyph_caustics.remedies.background_layer`, dark elsewhere), each half the
    row height, so the caustic keeps its size and each image row's light on the screen
    is the mean of its two lens rows. The layer costs light: where it is dark, its half
    of the row sends no light to the image (the zigzag fill returns it), so the caustic
    is half as bright as without the layer for the same S; the gaps beside near objects
    get the background at the same brightness as the rest of the image.

    Parameters
    ----------
    targets : PhysicalTargets
        Targets of shape (H, W), as made by :func:`physical_targets`.
    params : DesignParameters
        Uses ``setup`` and ``occlusion_amount``.

    Returns
    -------
    layered : PhysicalTargets
        Shape (2H, W): even rows the image, odd rows the layer (its pixels copy the
        background pixel's intensity, disparity, parallax and depth fraction; the
        others have intensity 0 and the image row's other values). ``scale`` adds
        ``occlusion_layer_pixels`` and ``image_row_height_m``.
    params : DesignParameters
        ``params`` with ``setup.row_height`` halved: the lens rows of the layered targets.

    Raises
    ------
    InputError
        A half row height below the smallest pixel size (a prism that diffracts).
    """
    from . import remedies
    from .parameters import Setup

    setup = params.setup
    inten = np.asarray(targets.intensity, dtype=np.float64)
    f = targets.depth_fraction if targets.depth_fraction is not None else np.zeros_like(inten)
    fields = (targets.disparity, targets.parallax, f)
    source, placed = remedies.background_layer(targets.disparity / setup.pixel_size,
                                               amount=params.occlusion_amount,
                                               active=targets.active)
    src = np.maximum(source, 0).ravel()

    def layer(a, dark=False):
        a = np.asarray(a, dtype=np.float64)
        other = np.zeros_like(a) if dark else a
        return np.where(placed, a.ravel()[src].reshape(a.shape), other)

    def interleave(a, b):
        out = np.empty((2 * a.shape[0], a.shape[1]))
        out[0::2], out[1::2] = a, b
        return np.ascontiguousarray(out)

    from .parameters import MIN_PIXEL_SIZE

    if setup.pixel_height / 2.0 < MIN_PIXEL_SIZE:
        raise InputError(
            f"the background layer halves the row height {setup.pixel_height * 1e3:.3g} mm to "
            f"{setup.pixel_height * 5e2:.3g} mm, below {MIN_PIXEL_SIZE * 1e3:g} mm, where a prism "
            "diffracts more than it refracts; use taller rows (--row-height-mm) or "
            "--occlusion offset")
    half = Setup(setup.screen_distance, setup.pixel_size, setup.pixel_height / 2.0)
    i2 = interleave(inten, layer(inten, dark=True))
    d2, p2, f2 = (interleave(a, layer(a)) for a in fields)
    scale = dict(targets.scale)
    scale.update({
        "occlusion_layer_pixels": int((placed & (inten.ravel()[src].reshape(inten.shape) > 0))
                                      .sum()),
        "image_row_height_m": float(setup.pixel_height),
        "active_pixels": int((i2 > 0).sum()),
        "layers": "lens row 2r = image row r, lens row 2r + 1 = its background layer (§6.3)",
    })
    return (PhysicalTargets(intensity=i2, disparity=d2, parallax=p2, scale=scale,
                            depth_fraction=f2),
            params.replace(setup=half))
