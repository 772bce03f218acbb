"""The width of a figure's text from the font's metrics, for layouts fixed in inches.

The figures of the lens folder (``preview.png``) and of the report are laid out without
a layout engine: their margins hold their labels, whose widths are measured here from
the font's metrics, without drawing or laying out an artist.
"""

from __future__ import annotations

__all__ = ["text_width"]


def text_width(strings, fontsize=10.0, family=None):
    """Width of the widest of some one-line strings in the default font, inches.

    Parameters
    ----------
    strings : iterable of str
    fontsize : float
        Points.
    family : str, optional
        A font family (e.g. ``"monospace"``); default matplotlib's.

    Returns
    -------
    float
        0 for no strings. A few per cent above the unhinted metrics, for the hinted
        rendering at the figures' resolution.
    """
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import text_to_path

    prop = FontProperties(size=fontsize, family=family)
    widths = [text_to_path.get_text_width_height_descent(s, prop, ismath=False)[0]
              for s in strings if s]
    return 1.05 * max(widths, default=0.0) / 72 + 0.02
