"""``preview.png``: the target beside the ideal caustic's red and cyan views and anaglyph.

The views are :func:`anaglyph_caustics.caustic.ideal_caustic` (each prism's light placed
where Eqs. 1-4 put it, at the designed intensity I_o of Eq. 7), shown as light on the wall
through the sRGB transfer function.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_file
from ..caustic import ideal_caustic
from ..design_types import LensDesign
from ..errors import InputError
from .figure_text import text_width

__all__ = ["preview_figure", "write_preview"]


def _srgb_encode(x):
    """Linear light in [0, 1] → sRGB display values (IEC 61966-2-1), clipped."""
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=float)), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _tick_label_width(axis, fontsize=7):
    """Width of an axis's widest major tick label within its view limits, inches."""
    lo, hi = sorted(axis.get_view_interval())
    locs = [v for v in axis.get_major_locator()() if lo <= v <= hi]
    return text_width(axis.get_major_formatter().format_ticks(locs) or ["0"], fontsize)


def _summary_lines(design):
    """Give the lines of text beside the target: the set-up, the material, the errors."""
    H, W = design.shape
    st = design.history
    act = design.active
    p = design.params
    ei = np.abs(design.intensity_error[act])
    ed = np.abs(design.disparity_error[act])
    return [
        f"{W} × {H} pixels of {p.setup.pixel_size * 1e3:.3g} × {p.setup.pixel_height * 1e3:.3g} mm",
        f"screen distance z_h = {p.setup.screen_distance * 1e3:.4g} mm",
        f"material {p.material.name}, λ = {p.glasses.wavelength_cyan * 1e9:.1f} / "
        f"{p.glasses.wavelength_red * 1e9:.1f} nm",
        f"mode {p.mode}, S = {p.overall_intensity:g}, ω^l = {p.error_balance:g}",
        f"max angle {np.degrees(p.max_angle):.1f}°, largest |target| "
        f"{np.abs(design.target_disparity[act]).max() * 1e3 if act.any() else 0:.3g} mm",
        f"relaxation: {int(st.overlaps[0])} overlaps, {len(st.overlaps) - 1} iterations",
        f"mean |e_i| = {ei.mean() if ei.size else 0:.4f} (95%: "
        f"{np.percentile(ei, 95) if ei.size else 0:.4f})",
        f"mean |e_d| = {ed.mean() if ed.size else 0:.4f} (95%: "
        f"{np.percentile(ed, 95) if ed.size else 0:.4f})",
        "views: designed intensity I_o on the target's scale",
    ]


def preview_figure(design: LensDesign, *, supersample: int = 2):
    """Draw the preview: target intensity and disparity, red view, cyan view, anaglyph.

    Two rows of panels in millimetres on the screen, the target above with a summary of
    the design beside it, what the lens makes below. The layout is fixed in inches (no
    layout engine, which would measure every label before drawing): beside each panel
    its y label and tick labels (measured once: the panels share their extent), beside
    the disparity its colour bar, above each panel its title, below it its x tick labels
    and label.

    Parameters
    ----------
    design : LensDesign
    supersample : int
        Grid cells per pixel of the views.

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas, 100 dpi.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator
    from matplotlib.transforms import ScaledTranslation

    im = ideal_caustic(design, supersample=supersample)
    H, W = design.shape
    ext_mm = [v * 1e3 for v in im["extent"]]
    aspect_img = (ext_mm[3] - ext_mm[2]) / (ext_mm[1] - ext_mm[0])
    lines = _summary_lines(design)
    # panels about as wide as the views have pixels (one screen pixel per view cell up to
    # 640 px)
    dpi = 100
    panel_w = min(max(W * supersample, 320), 640) / dpi
    fig_w = 3 * panel_w + 1.2
    bar = 0.08 + 0.15 + 7 / 72 + text_width(["−0.00"], 7)  # pad, bar, ticks, tick labels
    title_h = (2 * 9 * 1.25 + 6) / 72  # two lines of 9 pt and the pad
    x_room = 7 / 72 + 7 * 1.25 / 72 + (8 * 1.25 + 4) / 72 + 0.05  # ticks, labels, x label
    text_h = len(lines) * 9 * 1.2 / 72 + 0.1
    gap = 0.15
    titles = {
        (0, 0): "target intensity (light, sRGB display)",
        (1, 0): "target disparity (mm), d = x_cyan - x_red\n"
                "blue: in front of the screen, red: behind",
        (0, 1): "red view (left eye)",
        (1, 1): "cyan view (right eye)",
        (2, 1): "anaglyph: the ideal caustic through red/cyan glasses",
    }
    last_title_w = text_width([titles[2, 1]], 9)
    ylabel_w = text_width(["y (mm)"], 8)

    def layout(tick_w, right):
        """Give the figure's height, the panels' rectangles, the titles' lift, the cells.

        For y tick labels ``tick_w`` inches wide and a right margin of at least ``right``
        inches, more where the last panel's title is wider than its cell. An image
        taller than 1.5 times its width is narrower than its cell, centred in it; the top
        row is at least as high as the summary.
        """
        y_room = (8 * 1.25 + 4) / 72 + 7 / 72 + tick_w  # y label, ticks, tick labels
        room = fig_w - 3 * y_room - 2 * gap - bar  # for the three cells and the margin
        right = max(right, 1.2 * (0.05 + last_title_w / 2 - room / 6))
        cell = (room - right) / 3
        ph = min(cell * aspect_img, 1.5 * cell)
        pw = ph / aspect_img
        # above a panel lower than its y label, the title is higher by the label's excess
        lift = max(0.0, (ylabel_w - ph) / 2)
        top = max(title_h + lift + ph, text_h)
        fig_h = 0.1 + top + x_room + title_h + lift + ph + x_room

        def cell_x(col):
            return y_room + col * (cell + y_room + gap) + (bar if col == 2 else 0.0)

        def rect(col, row):
            y = fig_h - 0.1 - title_h - lift - ph - row * (top + x_room)
            return ((cell_x(col) + (cell - pw) / 2) / fig_w, y / fig_h, pw / fig_w, ph / fig_h)

        return fig_h, rect, lift, cell_x

    fig_h, rect, _, _ = layout(0.25, 0.2)
    fig = Figure(figsize=(fig_w, fig_h), dpi=dpi)
    FigureCanvasAgg(fig)
    disp = im["target_disparity"] * 1e3
    dmax = float(np.nanmax(np.abs(disp))) if np.isfinite(disp).any() else 1.0
    dmax = dmax if dmax > 0 else 1.0
    # the images are light on the wall (linear): shown through the sRGB transfer function,
    # as the simulated caustic is, so that both look as the wall would
    show = {k: _srgb_encode(im[k]) for k in ("target", "red", "cyan", "anaglyph")}
    grey = dict(cmap="gray", vmin=0, vmax=1)
    panels = [
        ((0, 0), show["target"], grey),
        ((1, 0), disp, dict(cmap="RdBu_r", vmin=-dmax, vmax=dmax)),
        ((0, 1), show["red"], grey),
        ((1, 1), show["cyan"], grey),
        ((2, 1), show["anaglyph"], {}),
    ]
    axes = []
    for (col, row), img, kw in panels:
        ax = fig.add_axes(rect(col, row))
        h = ax.imshow(img, extent=ext_mm, interpolation="nearest", origin="upper", **kw)
        ax.set_title(titles[col, row], fontsize=9, y=1.0)
        ax.set_xlabel("x on the screen (mm)", fontsize=8)
        ax.set_ylabel("y (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
        axes.append(((col, row), ax))
        if (col, row) == (1, 0):
            cax = fig.add_axes(rect(col, row))
            fig.colorbar(h, cax=cax).ax.tick_params(labelsize=7)
    # a scale in mm: at most five round ticks, fewer on a short side (as many as 7 pt
    # labels have room for)
    _, _, pw, ph = rect(0, 0)
    for _, ax in axes:
        for axis, length, per_label in ((ax.xaxis, pw * fig_w, 3), (ax.yaxis, ph * fig_h, 2)):
            n = int(np.clip(length * 72 / (7 * per_label), 1, 5))
            axis.set_major_locator(MaxNLocator(nbins=n, steps=[1, 2, 5, 10]))
    tick_w = _tick_label_width(axes[0][1].yaxis)
    # the last x tick label overhangs the right panel's end by half its width
    fig_h, rect, lift, cell_x = layout(tick_w,
                                       0.05 + 0.5 * _tick_label_width(axes[0][1].xaxis))
    fig.set_size_inches(fig_w, fig_h)
    for (col, row), ax in axes:
        ax.set_position(rect(col, row))
        if lift:
            ax.set_title(titles[col, row], fontsize=9, y=1.0, pad=6 + 72 * lift)
        # the axis labels where matplotlib would put them beside the tick labels, given
        # here so that drawing does not measure the tick labels for them
        ax.yaxis.set_label_coords(0.0, 0.5, transform=ax.transAxes + ScaledTranslation(
            -(7 / 72 + tick_w + 4 / 72), 0.0, fig.dpi_scale_trans))
        ax.xaxis.set_label_coords(0.5, 0.0, transform=ax.transAxes + ScaledTranslation(
            0.0, -(7 / 72 + 7 * 1.25 / 72 + 4 / 72), fig.dpi_scale_trans))
    x0, y0, w0, h0 = rect(1, 0)
    cax.set_position((x0 + w0 + 0.08 / fig_w, y0, 0.15 / fig_w, h0))
    # the summary in the top right corner, from the third column's left edge (at a smaller
    # size where it is too wide for the column)
    _, y0, _, h0 = rect(2, 0)
    left = cell_x(2) - ((8 * 1.25 + 4) / 72 + 7 / 72 + tick_w) + 0.1  # the column's y room
    fit = 0.95 * 9.0 * (fig_w - 0.05 - left) / text_width(lines, 9, family="monospace")
    size = min(9.0, np.floor(2 * fit) / 2)  # half points, a little below the fit (hinting)
    fig.text(left / fig_w, y0 + h0, "\n".join(lines), va="top", ha="left", fontsize=size,
             family="monospace")
    return fig


def write_preview(design: LensDesign, path, *, supersample: int = 2) -> Path:
    """Write ``preview.png``: target intensity and disparity, red view, cyan view, anaglyph.

    The intensity images are light on the wall and are shown sRGB-encoded, like the
    simulated caustic (:func:`preview_figure`). Deterministic byte for byte (matplotlib's
    Agg renderer, Pillow's PNG encoder, no time stamp or software tag).

    Parameters
    ----------
    design : LensDesign
    path : str or Path
    supersample : int
        Grid cells per pixel of the views.

    Returns
    -------
    Path
    """
    from PIL import Image

    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist; create it or choose another path")
    fig = preview_figure(design, supersample=supersample)
    fig.canvas.draw()
    # RGB (the figure is opaque) at zlib level 3: faster than Pillow's default level, and
    # smaller files here; no text chunks
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    with atomic_file(path) as tmp:
        Image.fromarray(rgb).save(tmp, format="png", compress_level=3,
                                  dpi=(fig.dpi, fig.dpi))
    return path
