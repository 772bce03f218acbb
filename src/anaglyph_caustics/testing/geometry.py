"""Synthetic lens geometries for the fabrication tests and benchmark.

The real row outlines come from :func:`anaglyph_caustics.geometry.build_geometry`; these
stand-ins have the same structure (:class:`~anaglyph_caustics.geometry_types.RowProfile`):
a flat top at ``z_top``, vertical sides at the common x extent, and a jagged bottom made
of random prism facets, vertical steps and 45° zigzag teeth, all above ``z_h``. They are
seeded, so a test or benchmark that uses them is reproducible.
"""

from __future__ import annotations

import numpy as np

from ..geometry_types import (
    SEG_FACET,
    SEG_OTHER,
    SEG_SIDE,
    SEG_TOP,
    SEG_VERTICAL,
    SEG_ZIGZAG,
    LensGeometry,
    RowProfile,
)

__all__ = ["synthetic_row", "synthetic_geometry"]


def synthetic_row(
    rng,
    *,
    row=0,
    n_pieces=20,
    width=0.04,
    margin=0.01,
    z_h=0.2,
    z_top=0.210,
    y_min=0.0,
    y_max=0.004,
    max_depth=0.004,
):
    """One random row outline with a flat top and a jagged, x-monotone bottom.

    Parameters
    ----------
    rng : numpy.random.Generator
    row : int
        Image row index stored in the profile.
    n_pieces : int
        Number of bottom pieces (facet, vertical step + facet, or zigzag tooth).
    width : float
        Width of the optical area, metres; the row spans ``[-width/2 - margin,
        width/2 + margin]``.
    margin : float
        Plain end margin on each side of the optical area, metres.
    z_h, z_top : float
        Lowest allowed bottom height and the flat top, metres.
    y_min, y_max : float
        Extrusion range, metres.
    max_depth : float
        Greatest height of the bottom above ``z_h``, metres (< ``z_top - z_h``).

    Returns
    -------
    RowProfile
    """
    x0, x1 = -width / 2 - margin, width / 2 + margin
    xa, xb = -width / 2, width / 2
    z_margin = z_h + max_depth
    # bottom chain from (x0, z_margin) to (x1, z_margin), x non-decreasing
    pts = [(x0, z_margin), (xa, z_margin)]
    kinds = [SEG_OTHER]
    pix = [-1]
    cuts = np.sort(rng.uniform(xa, xb, n_pieces - 1))
    edges = np.concatenate([[xa], cuts, [xb]])
    z_cur = z_margin
    for i in range(n_pieces):
        a, b = edges[i], edges[i + 1]
        if b - a < 1e-6:
            continue
        choice = rng.integers(0, 3)
        if choice == 2 and b - a > 4e-5:
            # 45° zigzag teeth between a and b, starting from z_cur
            n_teeth = int(rng.integers(1, 4))
            tooth = (b - a) / n_teeth
            amp = min(tooth / 2, z_cur - z_h)
            if amp > 1e-6:
                for t in range(n_teeth):
                    xm = a + (t + 0.5) * tooth
                    xe = a + (t + 1) * tooth
                    pts.append((xm, z_cur - amp))
                    kinds.append(SEG_ZIGZAG)
                    pix.append(-1)
                    pts.append((xe, z_cur))
                    kinds.append(SEG_ZIGZAG)
                    pix.append(-1)
                continue
        if choice >= 1:
            # vertical step to a new height, then a facet
            z_new = z_h + rng.uniform(0.0, max_depth)
            if abs(z_new - z_cur) > 1e-7:
                pts.append((a, z_new))
                kinds.append(SEG_VERTICAL)
                pix.append(-1)
                z_cur = z_new
        z_end = z_h + rng.uniform(0.0, max_depth)
        pts.append((b, z_end))
        kinds.append(SEG_FACET)
        pix.append(int(i))
        z_cur = z_end
    if abs(z_cur - z_margin) > 1e-7:
        pts.append((xb, z_margin))
        kinds.append(SEG_VERTICAL)
        pix.append(-1)
    pts.append((x1, z_margin))
    kinds.append(SEG_OTHER)
    pix.append(-1)
    # the chain's segments are kinds[0..]; close with right side, top, left side
    bottom = np.array(pts, dtype=np.float64)
    verts = np.concatenate([[[x0, z_top]], bottom, [[x1, z_top]]])
    seg_kind = np.array([SEG_SIDE, *kinds, SEG_SIDE, SEG_TOP], dtype=np.int8)
    seg_pix = np.array([-1, *pix, -1, -1], dtype=np.int32)
    return RowProfile(
        row=int(row),
        vertices=verts,
        segment_kind=seg_kind,
        segment_pixel=seg_pix,
        y_min=float(y_min),
        y_max=float(y_max),
    )


def synthetic_geometry(n_rows=5, n_pieces=20, *, seed=0, row_height=0.004, **kwargs):
    """Make a random lens of ``n_rows`` stacked rows (row 0 on top, largest y).

    Parameters
    ----------
    n_rows, n_pieces : int
        Rows and bottom pieces per row.
    seed : int
        Seed of the generator.
    row_height : float
        Extrusion length of every row, metres.
    **kwargs
        Passed to :func:`synthetic_row` (``width``, ``margin``, ``z_h``, ``z_top``...).

    Returns
    -------
    LensGeometry
    """
    rng = np.random.default_rng(seed)
    z_top = kwargs.pop("z_top", 0.210)
    rows = []
    for r in range(n_rows):
        y_max = (n_rows / 2 - r) * row_height
        rows.append(
            synthetic_row(
                rng,
                row=r,
                n_pieces=n_pieces,
                z_top=z_top,
                y_min=y_max - row_height,
                y_max=y_max,
                **kwargs,
            )
        )
    return LensGeometry(rows=tuple(rows), z_top=z_top, parameters={"synthetic": True})
