"""Plots of the report; every function returns ``(fig, ax)``.

They use :class:`matplotlib.figure.Figure` directly (no pyplot, no global state, no GUI
backend), so they are safe in tests and servers. Lengths are shown in millimetres and
angles in degrees, the units users read; the inputs are SI (metres, radians).
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .. import optics
from ..geometry_types import (
    SEG_FACET,
    SEG_SIDE,
    SEG_TOP,
    SEG_VERTICAL,
    SEG_ZIGZAG,
)
from . import layout

__all__ = [
    "fig_to_png",
    "plot_image",
    "plot_relaxation_history",
    "plot_parallax_vs_disparity",
    "plot_disparity_vs_alpha",
    "plot_row_profiles",
    "plot_sweep_errors",
]

_KIND_STYLE = {
    SEG_FACET: ("tab:blue", "prism facet"),
    SEG_VERTICAL: ("0.45", "vertical step"),
    SEG_ZIGZAG: ("tab:red", "45° zigzag fill"),
    SEG_TOP: ("black", "top / sides"),
    SEG_SIDE: ("black", "top / sides"),
}


def fig_to_png(fig, *, dpi=100) -> bytes:
    """PNG bytes of a figure, without a software or date stamp (deterministic).

    Drawn by Agg and encoded by Pillow: RGB where the figure is opaque (as every plot of
    the report is), else RGBA, at zlib level 3, which is faster than Pillow's default level
    and here also gives smaller files (the pixels are those of ``savefig``). A figure with
    a layout engine is laid out while it is drawn.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Its canvas becomes an Agg canvas.
    dpi : float
        Pixels per inch.

    Returns
    -------
    bytes
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    old = fig.dpi
    fig.set_dpi(dpi)
    try:
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
    finally:
        fig.set_dpi(old)
    pixels = rgba[..., :3] if rgba[..., 3].min() == 255 else rgba
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="png", compress_level=3, dpi=(dpi, dpi))
    return buf.getvalue()


_IMAGE_FIG_W = 5.2  # inches, the width of plot_image's figures


def plot_image(image, *, title="", cmap="gray", unit="", symmetric=False, mask=None,
               vmin=None, vmax=None):
    """Show one per-pixel map with a colour bar.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        Values to show (any unit; ``unit`` labels the colour bar).
    title : str
    cmap : str
        Matplotlib colour map.
    unit : str
        Colour-bar label.
    symmetric : bool
        Colour range symmetric about 0 (for signed errors and disparities).
    mask : ndarray of shape (H, W), bool, optional
        Pixels to show; the others are blank (e.g. pixels without a prism).

    Returns
    -------
    fig, ax
    """
    img = np.asarray(image, dtype=float).copy()
    if mask is not None:
        img[~np.asarray(mask, bool)] = np.nan
    finite = img[np.isfinite(img)]
    if symmetric and vmin is None and vmax is None:
        m = float(np.max(np.abs(finite))) if finite.size else 1.0
        m = m if m > 0 else 1.0
        vmin, vmax = -m, m
    h, w = img.shape
    fig = Figure(figsize=(_IMAGE_FIG_W, 4.0))
    ax = layout.axes_at(fig, 0.1, 0.1, 3.6, 3.6)
    im = ax.imshow(img, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title, y=1.0)
    ax.set_xticks([])
    ax.set_yticks([])
    cax = layout.axes_at(fig, 4.0, 0.1, 0.18, 3.0)
    cb = fig.colorbar(im, cax=cax)
    cb.set_label(unit)
    layout.place_images(fig, ax, cax, h / max(w, 1), fig_w=_IMAGE_FIG_W, label=bool(unit),
                        title_size=12 if title else 0)
    return fig, ax


def plot_relaxation_history(history):
    """Overlaps and mean errors over the relaxation iterations (paper, Fig. 9).

    Parameters
    ----------
    history : RelaxationHistory
        ``overlaps``, ``intensity_error_mean`` (|e_i^l|, Eq. 10) and
        ``disparity_error_mean`` (|e_d^l|, Eq. 11), each of shape (K,).

    Returns
    -------
    fig, ax
        ``ax`` holds the overlaps; a twin axis on the right holds the errors.
    """
    ov = np.asarray(history.overlaps, dtype=float)
    ei = np.asarray(history.intensity_error_mean, dtype=float)
    ed = np.asarray(history.disparity_error_mean, dtype=float)
    it = np.arange(ov.size)
    fig = Figure(figsize=(6.4, 3.6))
    ax = fig.subplots()
    ax.plot(it, ov, color="black", label="overlapping pairs")
    ax.set_xlabel("relaxation iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("overlapping prism pairs")
    ax2 = ax.twinx()
    ax2.plot(it, 100 * ei, color="tab:orange", label="mean |e_i| (Eq. 10)")
    ax2.plot(it, 100 * ed, color="tab:blue", label="mean |e_d| (Eq. 11)")
    ax2.set_ylabel("mean local error, %")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="center right", fontsize=8)
    ax.set_title("Relaxation: overlaps resolved, errors introduced (cf. Fig. 9)", y=1.0)
    layout.fit_axes(ax, twin=ax2)
    return fig, ax


def plot_parallax_vs_disparity(n_cyan, n_red, z_h, max_angle, *, disparity=None,
                               parallax=None, max_points=4000):
    """Parallax motion against disparity over α (paper, Fig. 7 right).

    The curve is ``optics.parallax_motion(α)`` against ``optics.disparity(α)`` (Eqs. 1-4
    and the corrected Eq. 9) for |α| up to ``max_angle``; the design's pixels are dots.

    Parameters
    ----------
    n_cyan, n_red : float
        Refractive indices at λ_cyan, λ_red.
    z_h : float
        Screen distance, metres.
    max_angle : float
        Largest |α|, radians.
    disparity, parallax : ndarray, optional
        The designed pixels' disparity (m) and parallax motion per unit Δz.
    max_points : int
        At most this many dots (an even subsample, deterministic).

    Returns
    -------
    fig, ax
    """
    a = np.linspace(-max_angle, max_angle, 401)
    d = np.asarray(optics.disparity(a, n_cyan, n_red, z_h))
    m = np.asarray(optics.parallax_motion(a, n_cyan, n_red))
    fig = Figure(figsize=(5.6, 4.0))
    ax = fig.subplots()
    if disparity is not None and parallax is not None:
        dd = np.asarray(disparity, float).ravel()
        mm = np.asarray(parallax, float).ravel()
        ok = np.isfinite(dd) & np.isfinite(mm)
        dd, mm = dd[ok], mm[ok]
        if dd.size > max_points:
            idx = np.linspace(0, dd.size - 1, max_points).astype(int)
            dd, mm = dd[idx], mm[idx]
        ax.plot(1e3 * dd, mm, ".", ms=2, color="tab:orange", alpha=0.6,
                label="designed pixels")
    ax.plot(1e3 * d, m, color="black", label=f"prism, |α| ≤ {math.degrees(max_angle):.1f}°")
    ax.axhline(0, color="0.8", lw=0.8)
    ax.axvline(0, color="0.8", lw=0.8)
    ax.set_xlabel(f"disparity d on the screen, mm (z_h = {z_h * 1e3:.0f} mm)")
    ax.set_ylabel("parallax motion per unit Δz, d_m/Δz")
    ax.set_title("Parallax motion vs disparity (cf. Fig. 7 right)", y=1.0)
    ax.legend(fontsize=8)
    layout.fit_axes(ax)
    return fig, ax


def plot_disparity_vs_alpha(n_cyan, n_red, z_h, max_angle, *, material=""):
    """Disparity against facet angle α, with the critical and the maximum angle marked.

    Disparity from Eqs. 1-4 at height ``z_h``; the asymptote d_tm of Eq. 6 is drawn too.

    Parameters
    ----------
    n_cyan, n_red : float
        Refractive indices at λ_cyan and λ_red.
    z_h : float
        Screen distance, metres.
    max_angle : float
        The design's largest |α|, radians.
    material : str
        Name for the title.

    Returns
    -------
    fig, ax
    """
    crit = float(optics.critical_angle(n_cyan))
    a = np.linspace(0.0, crit * (1 - 1e-4), 500)
    d = np.asarray(optics.disparity(a, n_cyan, n_red, z_h))
    dtm = optics.max_theoretical_disparity(n_cyan, n_red, z_h)
    fig = Figure(figsize=(5.6, 4.0))
    ax = fig.subplots()
    ax.plot(np.degrees(a), 1e3 * d, color="black", label="d(α), Eqs. 1-4")
    ax.axvline(math.degrees(crit), color="tab:red", ls="--",
               label=f"critical angle {math.degrees(crit):.2f}°")
    ax.axvline(math.degrees(max_angle), color="tab:blue", ls=":",
               label=f"max angle {math.degrees(max_angle):.1f}°")
    ax.axhline(1e3 * dtm, color="0.5", ls="-.", label=f"d_tm (Eq. 6) = {1e3 * dtm:.1f} mm")
    d_max = float(optics.disparity(max_angle, n_cyan, n_red, z_h))
    ax.plot([math.degrees(max_angle)], [1e3 * d_max], "o", color="tab:blue")
    ax.set_xlabel("facet angle α, degrees")
    ax.set_ylabel(f"disparity d, mm (z_h = {z_h * 1e3:.0f} mm)")
    ax.set_ylim(0, 1.08e3 * dtm)
    ax.set_title(f"Disparity vs α{' for ' + material if material else ''} "
                 f"(n_c={n_cyan:.4f}, n_r={n_red:.4f})", fontsize=10, y=1.0)
    ax.legend(fontsize=8, loc="upper left")
    layout.fit_axes(ax, title_size=10)
    return fig, ax


def _draw_outline(ax, row, *, x_window=None):
    """Draw one outline (mm) as one line per segment kind, its segments apart (NaN between).

    One artist per kind rather than one path per segment: the same picture, made and drawn
    in a fraction of the time for the thousands of segments of a row.
    """
    v = 1e3 * np.asarray(row.vertices, float)
    kinds = np.asarray(row.segment_kind).astype(int)
    seg = np.stack([v, np.roll(v, -1, axis=0)], axis=1)  # (N, 2, 2): start, end
    keep = np.ones(len(seg), bool)
    if x_window is not None:
        lo = seg[:, :, 0].min(axis=1)
        hi = seg[:, :, 0].max(axis=1)
        keep = (hi >= x_window[0]) & (lo <= x_window[1])
    by_label = {}
    for k in np.unique(kinds):
        colour, label = _KIND_STYLE.get(int(k), ("0.3", "other"))
        m = keep & (kinds == k)
        if m.any():
            by_label.setdefault(label, [colour, []])[1].append(seg[m])
    for label, (colour, parts) in by_label.items():
        segs = np.concatenate(parts)  # (M, 2, 2)
        xy = np.concatenate([segs, np.full((len(segs), 1, 2), np.nan)], axis=1).reshape(-1, 2)
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=0.9, label=label, solid_capstyle="butt")


def plot_row_profiles(geometry, *, rows=None, count=3, zoom_mm=None):
    """Draw a few row outlines to scale (equal axes, millimetres).

    Each chosen row gets two panels: the whole row, and a window of ``zoom_mm`` around
    its middle where the individual facets are visible.

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines (metres).
    rows : sequence of int, optional
        Indices into ``geometry.rows`` to draw (default ``count`` evenly spaced rows).
    count : int
        Number of rows when ``rows`` is not given.
    zoom_mm : float, optional
        Width of the zoomed window, mm (default four times the lens's thickness, 5 to
        30 mm, so that the window is about 4:1).

    Returns
    -------
    fig, ax
        ``ax`` is an array of shape (n_rows, 2).
    """
    all_rows = list(geometry.rows)
    if rows is None:
        k = min(count, len(all_rows))
        rows = np.unique(np.linspace(0, len(all_rows) - 1, k).round().astype(int)).tolist()
    chosen = [all_rows[i] for i in rows]
    if zoom_mm is None:
        allv = np.concatenate([np.asarray(r.vertices, float) for r in chosen])
        zoom_mm = float(np.clip(4e3 * np.ptp(allv[:, 1]), 5.0, 30.0))
    n = len(chosen)
    fig = Figure(figsize=(10, 1.25 * n + 0.7))
    # margins in inches: the x tick labels overhang the panels' ends; between the columns
    # the zoom's y label and tick labels; between the rows a panel's x tick labels and the
    # next one's title; at the bottom the x label and the legend
    title9 = (9 * 1.25 + 6) / 72
    ticks = layout.TICK + layout.TICK_LABEL
    legend_h = 0.32
    margins = dict(left=0.3, right=0.35, top=0.05 + title9,
                   bottom=0.05 + legend_h + layout.LABEL + ticks,
                   hspace=ticks + title9 + 0.05, nrows=n, ncols=2)
    ax = np.atleast_2d(fig.subplots(n, 2, squeeze=False, gridspec_kw=layout.grid_kw(
        fig, wspace=1.0, width_ratios=[2.2, 1], **margins)))
    for k, row in enumerate(chosen):
        v = 1e3 * np.asarray(row.vertices, float)
        _draw_outline(ax[k, 0], row)
        ax[k, 0].set_xlim(v[:, 0].min() - 2, v[:, 0].max() + 2)
        ax[k, 0].set_ylim(v[:, 1].min() - 1, v[:, 1].max() + 1)
        ax[k, 0].set_aspect("equal")
        ax[k, 0].set_title(f"row {row.row} (y = {1e3 * (row.y_min + row.y_max) / 2:.1f} mm), "
                           "to scale", fontsize=9, y=1.0)
        ax[k, 0].set_yticks([])  # a thin strip at true scale: heights are in the zoom
        ax[k, 1].set_ylabel("z, mm")
        facet = np.asarray(row.segment_kind) == SEG_FACET
        if facet.any():  # centre the zoom on the prisms, where the detail is
            mid = 0.5 * (v[:, 0] + np.roll(v[:, 0], -1))
            xc = float(np.median(mid[facet]))
        else:
            xc = 0.5 * (v[:, 0].min() + v[:, 0].max())
        win = (xc - zoom_mm / 2, xc + zoom_mm / 2)
        _draw_outline(ax[k, 1], row, x_window=win)
        ax[k, 1].set_xlim(*win)
        z_lo, z_hi = v[:, 1].min(), v[:, 1].max()
        pad = 0.05 * (z_hi - z_lo + 1e-9)
        ax[k, 1].set_ylim(z_lo - pad, z_hi + pad)
        ax[k, 1].set_aspect("equal", adjustable="box")
        ax[k, 1].set_title(f"{zoom_mm:.0f} mm around the prisms, to scale", fontsize=9, y=1.0)
        ax[k, 1].xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 5, 10]))
    # between the columns: the zoom's y label and its widest y tick label
    y_ticks = max(layout.tick_label_width(a.yaxis) for a in ax[:, 1])
    gap = layout.LABEL + layout.TICK + 0.15 + y_ticks
    fig.subplots_adjust(**layout.grid_kw(fig, wspace=gap, **margins))
    for a in ax.ravel():
        layout.label_offsets(a, left=layout.TICK + y_ticks, bottom=ticks)
    ax[-1, 0].set_xlabel("x, mm")
    ax[-1, 1].set_xlabel("x, mm")
    handles, labels = ax[0, 0].get_legend_handles_labels()
    for a in ax[1:, 0]:
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8,
               bbox_to_anchor=(0.5, 0.0))
    return fig, ax


def plot_sweep_errors(overall_intensities, error_balances, intensity_error, disparity_error):
    """Mean intensity and disparity error against S, one line per ω^l (cf. Fig. 14).

    Parameters
    ----------
    overall_intensities : sequence of float, length NS
        S values.
    error_balances : sequence of float, length NW
        ω^l values.
    intensity_error, disparity_error : ndarray of shape (NW, NS)
        Mean |e_i^l| and |e_d^l| over the active pixels.

    Returns
    -------
    fig, ax
        ``ax`` has two panels.
    """
    s = np.asarray(overall_intensities, float)
    ei = np.asarray(intensity_error, float)
    ed = np.asarray(disparity_error, float)
    fig = Figure(figsize=(9, 3.6))
    ax = fig.subplots(1, 2)
    for j, w in enumerate(error_balances):
        ax[0].plot(s, 100 * ei[j], "o-", label=f"ω^l = {w:g}")
        ax[1].plot(s, 100 * ed[j], "o-", label=f"ω^l = {w:g}")
    ax[0].set_title("mean intensity error |e_i| (Eq. 10)", y=1.0)
    ax[1].set_title("mean disparity error |e_d| (Eq. 11)", y=1.0)
    for a in ax:
        a.set_xlabel("overall intensity S")
        a.set_ylabel("%")
        a.legend(fontsize=8)
    # two panels, each with its y tick labels and label on the left
    y_room = layout.LABEL + layout.TICK + max(layout.tick_label_width(a.yaxis) for a in ax)
    fig.subplots_adjust(**layout.grid_kw(
        fig, left=0.1 + y_room, right=0.1 + 0.5 * layout.tick_label_width(ax[1].xaxis),
        bottom=0.1 + layout.LABEL + layout.TICK + layout.TICK_LABEL, top=0.1 + layout.TITLE,
        wspace=0.3 + y_room, ncols=2))
    return fig, ax


def plot_fabricated_profile(designed, fabricated, *, row_index=None, window_mm=4.0):
    """Draw a window of one row as designed and as the process's tool leaves it.

    Parameters
    ----------
    designed, fabricated : LensGeometry
        The designed rows and the as-fabricated ones (metres), same row order.
    row_index : int, optional
        Index into the rows (default: the middle row).
    window_mm : float
        Width of the window around the row's median facet, mm.

    Returns
    -------
    fig, ax
    """
    rows_d, rows_f = list(designed.rows), list(fabricated.rows)
    k = len(rows_d) // 2 if row_index is None else int(row_index)
    rd, rf = rows_d[k], rows_f[k]
    v = 1e3 * np.asarray(rd.vertices, float)
    facet = np.asarray(rd.segment_kind) == SEG_FACET
    mid = 0.5 * (v[:, 0] + np.roll(v[:, 0], -1))
    xc = float(np.median(mid[facet])) if facet.any() else float(np.median(v[:, 0]))
    win = (xc - window_mm / 2, xc + window_mm / 2)
    fig = Figure(figsize=(10, 3.2))
    ax = fig.subplots()
    for row, colour, label, width in ((rd, "0.6", "as designed", 2.2),
                                      (rf, "C3", "as fabricated", 1.0)):
        w = 1e3 * np.asarray(row.vertices, float)
        seg = np.stack([w, np.roll(w, -1, axis=0)], axis=1)
        lo, hi = seg[:, :, 0].min(axis=1), seg[:, :, 0].max(axis=1)
        keep = (hi >= win[0]) & (lo <= win[1])
        ax.add_collection(LineCollection(seg[keep], colors=colour, linewidths=width,
                                         label=label))
    inside = (v[:, 0] >= win[0]) & (v[:, 0] <= win[1])
    zs = v[inside, 1] if inside.any() else v[:, 1]
    z_top = v[:, 1].max()
    ax.set_xlim(*win)
    ax.set_ylim(zs.min() - 0.1, min(zs.max(), z_top) + 0.1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x, mm")
    ax.set_ylabel("z, mm")
    ax.set_title(f"row {rd.row}: {window_mm:g} mm of its bottom, to scale", fontsize=9, y=1.0)
    ax.legend(fontsize=8, loc="upper right")
    layout.fit_axes(ax, title_size=9)
    return fig, ax

