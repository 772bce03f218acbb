"""Rotation parallax, traced: the caustic under a sequence of small tilts (§3.1).

"For a slight rotation of the lens, a similar effect can be achieved with again a
different computation of α and Δx" (§3.1). A tilt of the lens about the prisms' axis y
is the same, for the optics, as the sun off the normal by the opposite angle, so the
tracer tilts the sun (``SimulationParameters.sun_tilt``) and keeps lens and screen. For
every tilt φ of the sequence one trace measures each pixel's centroid x on the design
screen; a straight-line fit of centroid against φ gives the pixel's **measured slope**
(metres per radian), compared with the **designed slope**

    s(α) = z_c r(α) + (z_top - z_c) / n (1 - tan α tan γ₀),

where ``r(α) = cos α / (cos β cos²(β - α))`` is the rotation parallax
(:func:`anaglyph_caustics.optics.rotation_parallax`), z_c the facet centre's height
(Fig. 8a), γ₀ = β - α the deviation at normal incidence, and the second term the first-
order shift of the ray inside the glass, from the flat top at ``z_top`` down to the facet
(it moves by (z_top - z_c) φ / n and, along the inclined facet, changes the exit
height). Every pixel moves with the sun by about z_c; the rotation *parallax* is how much
more the deviated pixels move.

The tilt tolerance: a facet of angle α reflects totally once the tilt passes
``asin(n sin(θ_c - |α|))`` (:func:`anaglyph_caustics.optics.tilt_limit`), a few degrees at
the paper's 40° limit.
"""

from __future__ import annotations

import math

import numpy as np

from .. import optics
from ..errors import InputError

__all__ = ["designed_tilt_slope", "trace_tilts", "tilt_tolerance", "simulate_tilts",
           "TILT_FOLDER"]


def designed_tilt_slope(design, z_top):
    """Designed motion of each pixel's centroid per radian of tilt, metres (see the notes).

    Parameters
    ----------
    design : LensDesign
        The design (its α, prism widths and set-up).
    z_top : float
        Height of the lens's flat top above the screen, metres.

    Returns
    -------
    ndarray of shape (H, W)
        s(α), metres per radian; NaN where no prism.
    """
    a = np.abs(np.asarray(design.alpha, dtype=float))
    w = np.asarray(design.prism_width, dtype=float)
    z_h = float(design.params.setup.screen_distance)
    z_c = z_h + 0.5 * w * np.tan(a)  # the facet centre's height, Fig. 8a
    r_rot = optics.rotation_parallax(a, design.n_cyan, design.n_red)
    g0 = 0.5 * (np.arcsin(design.n_cyan * np.sin(a)) + np.arcsin(design.n_red * np.sin(a))) - a
    glass = (float(z_top) - z_c) / design.n_mean * (1.0 - np.tan(a) * np.tan(g0))
    s = z_c * r_rot + glass
    return np.where(design.active, s, np.nan)


def tilt_tolerance(design) -> dict:
    """Tilt range before the design's steepest facet reflects totally (§3.1).

    Returns
    -------
    dict
        ``max_alpha_rad``, ``tilt_limit_rad`` (at λ_cyan, whose index is larger, so it
        reflects first), ``statement`` (one sentence for the report).
    """
    a = np.abs(np.asarray(design.alpha, float))[design.active]
    amax = float(a.max()) if a.size else 0.0
    lim = float(optics.tilt_limit(amax, design.n_cyan))
    return {
        "max_alpha_rad": amax,
        "tilt_limit_rad": lim,
        "statement": (f"The steepest facet, |α| = {math.degrees(amax):.1f}°, reflects λ_cyan "
                      f"totally once the lens is tilted by more than {math.degrees(lim):.2f}° "
                      "towards its deflection (asin(n sin(θ_c − |α|)); the paper notes that "
                      "total internal reflection is reached after a few degrees of rotation)."),
    }


def trace_tilts(design, geometry, tilts, params=None, *, min_photons: float = 50.0):
    """Trace the lens under each tilt and fit every pixel's motion (see the module notes).

    Parameters
    ----------
    design : LensDesign
        The design (set-up, material, pixel grid).
    geometry : LensGeometry
        Its row outlines.
    tilts : sequence of float
        Sun tilts φ, radians (at least two, |φ| ≤ 30°).
    params : SimulationParameters, optional
        Photons, seed, sun; its ``screen_distances`` and ``sun_tilt`` are replaced.
    min_photons : float
        Pixels with fewer photons at some tilt are left out of the fit.

    Returns
    -------
    dict
        ``tilts_rad`` (T,), ``centroid_x`` (T, H, W) metres, ``measured_slope`` and
        ``designed_slope`` (H, W) metres per radian, ``valid`` (H, W) bool, and the fit
        of measured against designed slope over the valid pixels: ``gain``,
        ``offset_m``, ``median_relative_error``, ``parallax_gain`` (the same fit after
        subtracting the slope of undeviated light, z_c + glass term at α = 0).
    """
    from .measure import WEIGHT_ENERGY, label_photon_energy
    from .parameters import SimulationParameters
    from .tracer import TraceLens, trace

    t = tuple(float(v) for v in tilts)
    if len(t) < 2 or len(set(t)) < 2:
        raise InputError("give at least two different tilts, e.g. --tilts -1,0,1 (degrees)")
    if any(abs(v) > math.radians(30) for v in t):
        raise InputError("tilts must lie within ±30°")
    p = params if params is not None else SimulationParameters()
    setup = design.params.setup
    z_h = float(setup.screen_distance)
    lens = TraceLens.from_design(design, geometry)
    cx = []
    ok = np.asarray(design.active, bool).copy()
    for phi in t:
        res = trace(lens, p.replace(sun_tilt=phi, screen_distances=(z_h,)))
        m = res.label_moments[0, :, :, WEIGHT_ENERGY]
        sw = m[..., 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            cx.append(m[..., 1] / sw)
        ok &= sw / label_photon_energy(res) >= min_photons  # photons behind each pixel
    cx = np.asarray(cx)
    tt = np.asarray(t)
    tm = tt - tt.mean()
    slope = np.where(ok, np.tensordot(tm, cx - cx.mean(axis=0), axes=(0, 0)) / (tm @ tm), np.nan)
    designed = designed_tilt_slope(design, geometry.z_top)
    v = ok & np.isfinite(slope) & np.isfinite(designed)
    if v.sum() < 3:
        raise InputError("too few pixels received light at every tilt; trace more photons or "
                         "use smaller tilts")
    x, y = designed[v], slope[v]
    gain, offset = np.polyfit(x, y, 1)
    # the parallax: what deviated pixels move beyond undeviated light at their height
    z_c0 = designed_tilt_slope_base(design, geometry.z_top)[v]
    pg = float(np.polyfit(x - z_c0, y - z_c0, 1)[0]) if np.ptp(x - z_c0) > 0 else math.nan
    return {
        "tilts_rad": tt,
        "centroid_x": cx,
        "measured_slope": slope,
        "designed_slope": designed,
        "valid": v,
        "gain": float(gain),
        "offset_m": float(offset),
        "parallax_gain": pg,
        "median_relative_error": float(np.median(np.abs(y / x - 1.0))),
    }


def designed_tilt_slope_base(design, z_top):
    """Slope of undeviated light (α = 0) at each prism's facet height, metres per radian."""
    a = np.abs(np.asarray(design.alpha, dtype=float))
    w = np.asarray(design.prism_width, dtype=float)
    z_h = float(design.params.setup.screen_distance)
    z_c = z_h + 0.5 * w * np.tan(a)
    return z_c + (float(z_top) - z_c) / design.n_mean


#: Folder of a lens folder that holds the traced tilt sequence.
TILT_FOLDER = "tilt"


def simulate_tilts(lens_dir, tilts, params=None) -> dict:
    """Trace a lens folder under a tilt sequence and write ``lens_dir/tilt/`` atomically.

    Parameters
    ----------
    lens_dir : str, Path or LensFolder
        A lens folder with geometry, or what
        :func:`~anaglyph_caustics.exchange.lens_folder.read_lens_folder` read from one.
    tilts : sequence of float
        Tilts, radians (``simulate --tilts`` takes degrees).
    params : SimulationParameters, optional
        Photons, seed, sun.

    Returns
    -------
    dict
        The summary written to ``tilt/tilt.json``: tilts, the fit (``gain``,
        ``parallax_gain``, ``median_relative_error``, ``offset_m``), the tolerance
        (:func:`tilt_tolerance`), the designed and measured slope ranges; the per-pixel
        ``measured_slope.npy``, ``designed_slope.npy`` and ``centroid_x.npy`` lie beside it.
    """
    import json
    from pathlib import Path

    from .._atomic import atomic_folder
    from ..exchange.lens_folder import as_lens_folder

    lens = as_lens_folder(lens_dir)
    lens_dir, design, geometry = lens.path, lens.design, lens.geometry
    r = trace_tilts(design, geometry, tilts, params)
    v = r["valid"]
    summary = {
        "tilts_rad": [float(x) for x in r["tilts_rad"]],
        "tilts_deg": [math.degrees(float(x)) for x in r["tilts_rad"]],
        "mode": design.params.mode,
        "gain": r["gain"],
        "offset_m_per_rad": r["offset_m"],
        "parallax_gain": r["parallax_gain"],
        "median_relative_error": r["median_relative_error"],
        "fitted_pixels": int(v.sum()),
        "designed_slope_m_per_rad": [float(np.min(r["designed_slope"][v])),
                                     float(np.max(r["designed_slope"][v]))],
        "measured_slope_m_per_rad": [float(np.min(r["measured_slope"][v])),
                                     float(np.max(r["measured_slope"][v]))],
        "tolerance": tilt_tolerance(design),
        "model": "sun tilted in the x-z plane (equal to tilting lens and screen about y); "
                 "slope = least-squares fit of each pixel's centroid x against the tilt",
        "photons_per_tilt": int(params.photons) if params is not None else None,
    }
    with atomic_folder(Path(lens_dir) / TILT_FOLDER, overwrite=True) as tmp:
        for name in ("measured_slope", "designed_slope", "centroid_x"):
            np.save(tmp / f"{name}.npy", np.asarray(r[name], dtype=np.float32))
        (tmp / "tilt.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
