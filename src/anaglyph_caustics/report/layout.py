"""Fixed figure layouts: axes placed by margins in inches, without a layout engine.

A layout engine (``constrained``, ``tight``) measures every title, label and tick label of
a figure before it draws it, which costs about as much as drawing the figure. The report's
figures have known sizes and fonts, so their axes are placed directly: margins and gaps in
inches, converted to figure fractions. Where a margin must hold tick labels whose text
depends on the data (a count of pixels, an error in %), :func:`tick_label_width` measures
those labels with the font's metrics (:func:`.text_width`, shared with ``preview.png``),
which is cheap (no artist is drawn or laid out).

All lengths are inches; font sizes are points.
"""

from __future__ import annotations

import numpy as np

from ..exchange.figure_text import text_width

__all__ = [
    "LABEL",
    "TITLE",
    "TICK",
    "TICK_LABEL",
    "axes_at",
    "fit_axes",
    "label_offsets",
    "place_images",
    "grid_kw",
    "text_width",
    "tick_label_width",
]

#: Height of one line of axis label (10 pt text and its 4 pt pad), inches.
LABEL = (10 * 1.25 + 4) / 72
#: Height of one line of axes title (12 pt text and its 6 pt pad), inches.
TITLE = (12 * 1.25 + 6) / 72
#: Room of the ticks and the pad before their labels (3.5 pt each), inches.
TICK = 7 / 72
#: Height of a line of 10 pt tick labels, inches.
TICK_LABEL = 10 * 1.25 / 72


def axes_at(fig, left, bottom, width, height, **kw):
    """Add axes whose rectangle is given in inches from the figure's lower left corner.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    left, bottom, width, height : float
        The axes' rectangle (without its labels), inches.
    **kw
        Passed to :meth:`~matplotlib.figure.Figure.add_axes`.

    Returns
    -------
    matplotlib.axes.Axes
    """
    w, h = fig.get_size_inches()
    return fig.add_axes((left / w, bottom / h, width / w, height / h), **kw)


def grid_kw(fig, *, left, right, bottom, top, wspace=0.0, hspace=0.0, nrows=1, ncols=1,
            **kw):
    """``gridspec_kw`` for :meth:`~matplotlib.figure.Figure.subplots` with margins in inches.

    The same keywords without ``**kw`` suit :meth:`~matplotlib.figure.Figure.subplots_adjust`.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    left, right, bottom, top : float
        Margins between the figure's edges and the grid of axes, inches.
    wspace, hspace : float
        Gaps between the columns and between the rows, inches.
    nrows, ncols : int
        The grid's shape.
    **kw
        Further gridspec keywords (``width_ratios``, ...).

    Returns
    -------
    dict
    """
    w, h = fig.get_size_inches()
    col = (w - left - right - (ncols - 1) * wspace) / ncols  # mean column width
    row = (h - bottom - top - (nrows - 1) * hspace) / nrows
    if col <= 0 or row <= 0:
        raise ValueError("the margins leave no room for the axes")
    return {"left": left / w, "right": 1 - right / w, "bottom": bottom / h, "top": 1 - top / h,
            "wspace": wspace / col, "hspace": hspace / row, **kw}


def tick_label_width(axis, fontsize=10.0):
    """Width of an axis's widest major tick label within its view limits, inches.

    The labels are those the axis's locator and formatter give for the current view
    limits (set them, or add the data, first), measured by :func:`text_width`.

    Parameters
    ----------
    axis : matplotlib.axis.Axis
    fontsize : float
        The tick labels' size, points.

    Returns
    -------
    float
    """
    lo, hi = sorted(axis.get_view_interval())
    locs = np.asarray(axis.get_major_locator()(), float)
    eps = 1e-9 * max(abs(hi - lo), 1e-300)
    locs = locs[(locs >= lo - eps) & (locs <= hi + eps)]
    return text_width(axis.get_major_formatter().format_ticks(locs), fontsize)


def fit_axes(ax, *, twin=None, title=True, xlabel=True, ylabel=True, pad=0.1,
             tick_size=10.0, label_size=10.0, title_size=12.0, top_extra=0.0):
    """Place one axes (and its twin on the right) so that its labels fit the figure.

    The left margin holds the y label and the widest y tick label, the right one the
    twin's (or half of the last x tick label, which overhangs the axes' end), the bottom
    the x tick labels and the x label, the top the title. Set the data and the limits
    first: the tick labels are measured (:func:`tick_label_width`) for the limits then.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    twin : matplotlib.axes.Axes, optional
        The axes made by ``ax.twinx()``, whose y axis is on the right.
    title, xlabel, ylabel : bool
        Whether ``ax`` has a title, an x label, a y label (and ``twin`` a y label).
    pad : float
        Margin between the labels and the figure's edges, inches.
    tick_size, label_size, title_size : float
        Font sizes of the tick labels, the axis labels and the title, points.
    top_extra : float
        More room above the title, inches (a second title line).
    """
    fig = ax.get_figure()
    w, h = fig.get_size_inches()
    label = (label_size * 1.25 + 4) / 72
    tick_h = tick_size * 1.25 / 72
    left = pad + (label if ylabel else 0.0) + TICK + tick_label_width(ax.yaxis, tick_size)
    if twin is not None:
        right = pad + label + TICK + tick_label_width(twin.yaxis, tick_size)
    else:
        right = pad + 0.5 * tick_label_width(ax.xaxis, tick_size)
    bottom = pad + (label if xlabel else 0.0) + TICK + tick_h
    top = pad + ((title_size * 1.25 + 6) / 72 if title else 0.0) + top_extra
    ax.set_position((left / w, bottom / h, 1 - (left + right) / w, 1 - (bottom + top) / h))
    label_offsets(ax, left=left - pad - label if ylabel else None,
                  bottom=TICK + tick_h if xlabel else None)
    if twin is not None:
        label_offsets(twin, right=right - pad - label)


def label_offsets(ax, *, left=None, right=None, bottom=None, labelpad=4.0):
    """Put an axes' axis labels at given distances outside its edges (inches).

    The distances are those of the tick labels' outer edges (as :func:`fit_axes` measured
    them); the labels sit ``labelpad`` points beyond, where matplotlib would put them
    after measuring every tick label while drawing. Given here, the drawing skips that
    measurement. ``None`` leaves a label to matplotlib.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    left, right : float, optional
        From the left (right) edge to the y label's side towards the axes, inches.
    bottom : float, optional
        From the bottom edge to the x label's top, inches.
    labelpad : float
        Points.
    """
    from matplotlib.transforms import ScaledTranslation

    fig = ax.get_figure()
    pad = labelpad / 72
    if left is not None:
        ax.yaxis.set_label_coords(0.0, 0.5, transform=ax.transAxes + ScaledTranslation(
            -(left + pad), 0.0, fig.dpi_scale_trans))
    if right is not None:
        ax.yaxis.set_label_coords(1.0, 0.5, transform=ax.transAxes + ScaledTranslation(
            right + pad, 0.0, fig.dpi_scale_trans))
    if bottom is not None:
        ax.xaxis.set_label_coords(0.5, 0.0, transform=ax.transAxes + ScaledTranslation(
            0.0, -(bottom + pad), fig.dpi_scale_trans))


def place_images(fig, axes, cax, aspect, *, fig_w, title_size=12.0, label=True,
                 min_height=2.0):
    """Size a figure to a grid of image axes and one colour bar on their right (inches).

    The images keep their pixels square: each axes gets the images' aspect ``aspect``
    (height / width), no taller than 1.2 times its width, and the figure's height follows
    (at least ``min_height`` of image area). The bar spans 85 % of the images' height,
    with its tick labels (measured) and its label beside it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    axes : array of Axes, shape (nrows, ncols)
        The image axes, one title line above each.
    cax : matplotlib.axes.Axes
        The colour bar's axes.
    aspect : float
        Height / width of the images.
    fig_w : float
        The figure's width, inches.
    title_size : float
        Points (0: no titles).
    label : bool
        Whether the bar has a label.
    min_height : float
        Inches.
    """
    axes = np.atleast_2d(axes)
    nrows, ncols = axes.shape
    pad, bar_pad, bar_w, gap_x = 0.1, 0.15, 0.18, 0.15
    title = (title_size * 1.25 + 6) / 72 if title_size else 0.0
    right = (bar_pad + bar_w + TICK + tick_label_width(cax.yaxis)
             + (LABEL if label else 0.0) + pad)
    iw = (fig_w - pad - right - (ncols - 1) * gap_x) / ncols
    ih = min(iw * aspect, 1.2 * iw)
    iw = ih / aspect
    gap_y = title + 0.1
    grid_w = ncols * iw + (ncols - 1) * gap_x
    grid_h = nrows * ih + (nrows - 1) * gap_y
    area = max(grid_h, min_height)
    fig_h = pad + area + title + pad
    fig.set_size_inches(fig_w, fig_h)
    x0 = pad + (fig_w - pad - right - grid_w) / 2
    y0 = pad + (area - grid_h) / 2
    for i in range(nrows):
        for j in range(ncols):
            axes[i, j].set_position(((x0 + j * (iw + gap_x)) / fig_w,
                                     (y0 + (nrows - 1 - i) * (ih + gap_y)) / fig_h,
                                     iw / fig_w, ih / fig_h))
    bh = 0.85 * area
    cax.set_position(((x0 + grid_w + bar_pad) / fig_w, (pad + (area - bh) / 2) / fig_h,
                      bar_w / fig_w, bh / fig_h))
