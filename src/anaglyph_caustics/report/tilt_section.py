"""The report's rotation-parallax plots (§3.1): tilt tolerance and the traced tilt sequence.

Shown when the design is in ``rotation`` mode or the folder holds a traced tilt sequence
(``tilt/tilt.json``, from ``simulate --tilts``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .. import optics
from . import layout

__all__ = ["plot_tilt_tolerance", "plot_tilt_slopes", "tilt_figures"]


def plot_tilt_tolerance(design):
    """Fraction of the lit pixels whose facet still refracts, against the tilt (§3.1).

    A facet of angle α reflects λ_cyan totally once the tilt towards its deflection passes
    :func:`anaglyph_caustics.optics.tilt_limit`; facets of the other sign tolerate the
    mirrored tilt.

    Returns
    -------
    fig, ax
    """
    a = np.asarray(design.alpha, float)[design.active]
    lim = optics.tilt_limit(a, design.n_cyan)
    # the other side: tilting against the deflection, until α - φ_in passes -θ_c
    tc = math.asin(1.0 / design.n_cyan)
    other = np.arcsin(np.clip(design.n_cyan * np.sin(np.clip(tc + np.abs(a), None, math.pi / 2)),
                              -1, 1))
    phi = np.radians(np.linspace(-25, 25, 501))
    pos = np.where(a >= 0, lim, other)  # limit for positive tilts
    neg = np.where(a >= 0, other, lim)  # for negative tilts
    frac = [np.mean(np.where(p >= 0, pos > p, neg > -p)) for p in phi]
    fig = Figure(figsize=(5.2, 3.4))
    ax = fig.subplots()
    ax.plot(np.degrees(phi), 100 * np.asarray(frac))
    p_lim = float(pos.min()) if a.size else math.pi / 2
    n_lim = float(neg.min()) if a.size else math.pi / 2
    for v in (p_lim, -n_lim):
        if abs(v) < math.radians(25):
            ax.axvline(math.degrees(v), color="C3", lw=0.8, ls="--")

    def side(v):
        return f"{math.degrees(v):.2f}°" if v < math.radians(89) else "never"

    ax.set_xlabel("tilt of the lens about the prisms' axis, degrees")
    ax.set_ylabel("lit pixels still refracting, %")
    ax.set_ylim(-2, 102)
    ax.set_title(f"Tilt tolerance: first total internal reflection at +{side(p_lim)} "
                 f"and −{side(n_lim)}", fontsize=9, y=1.0)
    layout.fit_axes(ax, title_size=9)
    return fig, ax


def plot_tilt_slopes(designed, measured, valid, summary):
    """Measured against designed motion per degree of tilt, one dot per pixel.

    Returns
    -------
    fig, ax
    """
    d = np.asarray(designed, float)[valid] * math.radians(1) * 1e3
    m = np.asarray(measured, float)[valid] * math.radians(1) * 1e3
    fig = Figure(figsize=(5.2, 3.6))
    ax = fig.subplots()
    ax.plot(d, m, ".", ms=2, alpha=0.6)
    lo, hi = float(min(d.min(), m.min())), float(max(d.max(), m.max()))
    ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="designed = measured")
    ax.set_xlabel("designed motion, mm per degree of tilt")
    ax.set_ylabel("traced motion, mm per degree")
    ax.set_title(f"Traced tilt sequence {', '.join(f'{t:g}' for t in summary['tilts_deg'])}°: "
                 f"gain {summary['gain']:.3f}, parallax gain {summary['parallax_gain']:.3f}",
                 fontsize=8, y=1.0)
    ax.legend(fontsize=7)
    layout.fit_axes(ax, title_size=8)
    return fig, ax


def tilt_figures(lens_dir, design):
    """``(kind, payload, caption)`` entries for the report (empty when not relevant)."""
    from ..simulation.tilt import TILT_FOLDER, tilt_tolerance

    folder = Path(lens_dir) / TILT_FOLDER
    has_seq = (folder / "tilt.json").is_file()
    if design.params.mode != "rotation" and not has_seq:
        return []
    tol = tilt_tolerance(design)
    out = [("fig", plot_tilt_tolerance(design),
            "Tilt tolerance (§3.1): the share of lit pixels whose facet still refracts as the "
            "lens is tilted. " + tol["statement"])]
    if has_seq:
        summary = json.loads((folder / "tilt.json").read_text())
        designed = np.load(folder / "designed_slope.npy")
        measured = np.load(folder / "measured_slope.npy")
        valid = np.isfinite(designed) & np.isfinite(measured)
        out.append(("fig", plot_tilt_slopes(designed, measured, valid, summary),
                    "Rotation parallax, traced: each pixel's motion per degree of tilt, from a "
                    "straight-line fit over the tilt sequence, against the design "
                    f"(median relative error {100 * summary['median_relative_error']:.1f} %)."))
    return out
