"""The error-map figure of ``simulation/``, drawn with Pillow (no matplotlib import).

Four signed maps side by side, each in a diverging colour map centred on zero, with its
title and a colour bar labelled with the limits. Drawing it with Pillow costs tens of
milliseconds; importing matplotlib alone costs most of a second, more than the rest of
the pictures together.

The colour maps are ColorBrewer's 11-class diverging schemes RdBu and PuOr
(C. A. Brewer, colorbrewer2.org), reversed and linearly interpolated between the 11
colours, as matplotlib's ``RdBu_r`` and ``PuOr_r`` are (checked against matplotlib by the
tests).
"""

from __future__ import annotations

import numpy as np

__all__ = ["DIVERGING", "colour_map", "error_figure"]

#: ColorBrewer's 11-class diverging schemes, from the low end to the high end of
#: matplotlib's maps of the same names (without ``_r``).
DIVERGING = {
    "RdBu": ("67001f", "b2182b", "d6604d", "f4a582", "fddbc7", "f7f7f7", "d1e5f0", "92c5de",
             "4393c3", "2166ac", "053061"),
    "PuOr": ("7f3b08", "b35806", "e08214", "fdb863", "fee0b6", "f7f7f7", "d8daeb", "b2abd2",
             "8073ac", "542788", "2d004b"),
}

#: Colour of pixels without a value (NaN).
_NAN_RGB = (235, 235, 235)


def colour_map(name: str, n: int = 256) -> np.ndarray:
    """Lookup table of a diverging map, e.g. ``"RdBu_r"``.

    Parameters
    ----------
    name : str
        A key of :data:`DIVERGING`, optionally with ``_r`` for the reversed map.
    n : int
        Entries of the table.

    Returns
    -------
    ndarray of shape (n, 3)
        RGB in [0, 1], entry 0 for the low end.
    """
    base, rev = (name[:-2], True) if name.endswith("_r") else (name, False)
    pts = np.array([[int(h[i:i + 2], 16) for i in (0, 2, 4)] for h in DIVERGING[base]]) / 255
    if rev:
        pts = pts[::-1]
    t = np.linspace(0.0, 1.0, n)
    knots = np.linspace(0.0, 1.0, len(pts))
    return np.stack([np.interp(t, knots, pts[:, j]) for j in range(3)], axis=-1)


def _font(size):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow without FreeType: the bitmap font
        return ImageFont.load_default()


def _map_rgb(v, lim, lut):
    """(H, W) signed values → (H, W, 3) uint8 through ``lut`` over [-lim, lim]."""
    finite = np.isfinite(v)
    idx = np.clip(np.round((np.where(finite, v, 0.0) / lim + 1.0) * 0.5 * (len(lut) - 1)),
                  0, len(lut) - 1).astype(np.intp)
    # the table in 8 bits first: the same bytes as rounding every pixel's colour
    rgb = np.round(lut * 255.0).astype(np.uint8)[idx]
    rgb[~finite] = _NAN_RGB
    return rgb


def error_figure(panels, *, panel_width: int = 440) -> np.ndarray:
    """Draw signed maps in a grid of two columns, each with a title and a colour bar.

    Parameters
    ----------
    panels : sequence of (ndarray of shape (H, W), str, str) or (…, float)
        ``(values, title, colour map name)``; each map is shown over ``[-m, m]``, m its
        largest finite ``|value|`` (1 where there is none), or the fourth entry when
        given; NaN in a very light grey.
    panel_width : int
        Width of each map in pixels (scaled by whole factors, nearest neighbour, so every
        image pixel stays a visible square).

    Returns
    -------
    ndarray of shape (Hf, Wf, 3), uint8
        The figure.
    """
    from PIL import Image, ImageDraw

    title_font, tick_font = _font(14), _font(12)
    pad, bar_w, title_h, label_w, foot = 12, 14, 22, 64, 8
    tiles = []
    for values, title, cmap, *fixed in panels:
        v = np.asarray(values, dtype=float)
        if fixed:
            lim = float(fixed[0])
        else:
            lim = float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 1.0
        lim = lim if lim > 0 else 1.0
        k = max(1, panel_width // max(1, v.shape[1]))
        img = np.repeat(np.repeat(_map_rgb(v, lim, colour_map(cmap)), k, 0), k, 1)
        h, w = img.shape[:2]
        tile = Image.new("RGB", (w + pad + bar_w + label_w, h + title_h + foot), "white")
        tile.paste(Image.fromarray(img), (0, title_h))
        bar = _map_rgb(np.linspace(lim, -lim, h)[:, None] * np.ones((1, bar_w)), lim,
                       colour_map(cmap))
        tile.paste(Image.fromarray(bar), (w + pad, title_h))
        d = ImageDraw.Draw(tile)
        d.text((0, 2), title, fill="black", font=title_font)
        x_lab = w + pad + bar_w + 7
        for frac, val in ((0.0, lim), (0.5, 0.0), (1.0, -lim)):
            y = title_h + frac * (h - 1)
            d.line([(w + pad + bar_w, y), (x_lab - 1, y)], fill="black")
            d.text((x_lab, y), f"{val:+.3g}" if val else "0", fill="black", font=tick_font,
                   anchor="lm")
        tiles.append(tile)
    cols = 2
    rows = -(-len(tiles) // cols)
    cw = max(t.width for t in tiles) + pad
    ch = max(t.height for t in tiles) + pad
    fig = Image.new("RGB", (cols * cw + pad, rows * ch + pad), "white")
    for i, t in enumerate(tiles):
        fig.paste(t, (pad + (i % cols) * cw, pad + (i // cols) * ch))
    return np.asarray(fig)
