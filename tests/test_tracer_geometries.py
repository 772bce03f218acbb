"""Small hand-built lens geometries for the tracer tests, and checks that they are valid.

The real builder lives in ``geometry/``; these outlines are built directly from the
definitions of ``geometry_types`` so that the tracer can be tested on its own.
"""

import math

import numpy as np

from anaglyph_caustics.geometry_types import (
    SEG_FACET,
    SEG_OTHER,
    SEG_SIDE,
    SEG_TOP,
    SEG_VERTICAL,
    SEG_ZIGZAG,
    LensGeometry,
    RowProfile,
)
from anaglyph_caustics.materials import MATERIALS, Glasses
from anaglyph_caustics.optics import alpha_for_shift

PMMA = MATERIALS["pmma"]
LAMBDA_C = Glasses().wavelength_cyan
LAMBDA_R = Glasses().wavelength_red
PMMA_C = float(PMMA.refractive_index(LAMBDA_C))
PMMA_R = float(PMMA.refractive_index(LAMBDA_R))


def _row(row, verts, kinds, pix, y0, y1):
    verts = np.asarray(verts, dtype=float)
    return RowProfile(
        row=row,
        vertices=verts,
        segment_kind=np.asarray(kinds, dtype=np.int8),
        segment_pixel=np.asarray(pix, dtype=np.int32),
        y_min=y0,
        y_max=y1,
    )


def slab_row(row, x0, x1, z_bottom, z_top, y0, y1, bottom_kind=SEG_FACET, pixel=0):
    """A rectangle; its bottom is one segment of ``bottom_kind`` serving ``pixel``."""
    verts = [(x0, z_bottom), (x1, z_bottom), (x1, z_top), (x0, z_top)]
    kinds = [bottom_kind, SEG_SIDE, SEG_TOP, SEG_SIDE]
    pix = [pixel if bottom_kind == SEG_FACET else -1, -1, -1, -1]
    return _row(row, verts, kinds, pix, y0, y1)


def slab(width=1e-3, thickness=2e-3, z_bottom=0.2, height=1e-3, bottom_kind=SEG_FACET):
    """One row, centred on x = 0 and y = 0."""
    r = slab_row(0, -width / 2, width / 2, z_bottom, z_bottom + thickness, -height / 2,
                 height / 2, bottom_kind)
    return LensGeometry((r,), z_bottom + thickness)


def prism(alpha, width=1e-3, z_h=0.2, thickness=3e-3, height=1e-3, x_centre=0.0, pixel=0):
    """One prism of facet angle ``alpha`` > 0 (high on the left), lowest point at z_h."""
    xl = x_centre - width / 2
    xr = x_centre + width / 2
    zt = z_h + width * math.tan(alpha) + thickness
    verts = [(xr, z_h), (xr, zt), (xl, zt), (xl, z_h + width * math.tan(alpha))]
    kinds = [SEG_SIDE, SEG_TOP, SEG_SIDE, SEG_FACET]
    pix = [-1, -1, -1, pixel]
    r = _row(0, verts, kinds, pix, -height / 2, height / 2)
    return LensGeometry((r,), zt)


def prism_row(shifts, n_c=PMMA_C, n_r=PMMA_R, pixel_size=1e-3, z_h=0.2, thickness=2e-3,
              height=1e-3, row=0, y_centre=0.0, x_offset=0.0, active=None):
    """A row of adjacent prisms, one per pixel, each facet the pixel's width.

    Prism ``c`` sits at the pixel column ``c`` moved by ``x_offset`` and sends its light
    ``shifts[c]`` (m, > 0) to the right (Eq. 5 solved with ``optics.alpha_for_shift``);
    neighbouring prisms are joined by vertical steps, their lowest points all at ``z_h``
    (Fig. 10a). Pixels where ``active`` is False get a 45° zigzag tooth instead.
    """
    shifts = np.asarray(shifts, dtype=float)
    w = shifts.size
    active = np.ones(w, bool) if active is None else np.asarray(active, bool)
    alphas = alpha_for_shift(shifts, n_c, n_r, z_h, width=pixel_size)
    xs = (np.arange(w + 1) - w / 2) * pixel_size + x_offset
    zt = z_h + pixel_size * max(np.tan(alphas).max(), 0.5) + thickness
    verts, kinds, pix = [], [], []

    def add(v, k, p=-1):
        if verts and np.allclose(verts[-1], v, rtol=0, atol=1e-15):
            kinds[-1] = k  # same point: the previous segment is replaced
            pix[-1] = p
            return
        verts.append(v)
        kinds.append(k)
        pix.append(p)

    # bottom, left to right
    for c in range(w):
        if active[c]:
            add((xs[c], z_h + pixel_size * math.tan(alphas[c])), SEG_FACET, c)
            end = (xs[c + 1], z_h)
        else:
            add((xs[c], z_h + pixel_size / 2), SEG_ZIGZAG)
            add((xs[c] + pixel_size / 2, z_h), SEG_ZIGZAG)
            end = (xs[c + 1], z_h + pixel_size / 2)
        if c < w - 1:
            add(end, SEG_VERTICAL)
    add(end, SEG_SIDE)
    verts += [(xs[-1], zt), (xs[0], zt)]
    kinds += [SEG_TOP, SEG_SIDE]
    pix += [-1, -1]
    r = _row(row, verts, kinds, pix, y_centre - height / 2, y_centre + height / 2)
    return r, alphas, float(zt)


def synthetic_lens(width_px=40, height_px=4, pixel_size=1e-3, z_h=0.2, seed=1,
                   mean_shift=0.1, inactive=0.0):
    """A lens of ``height_px`` rows of prisms that light their own pixels.

    Every row is shifted left by ``mean_shift · z_h`` and its prisms send their light
    that far right, ± 0.3 pixel (random), so each prism lights (about) its pixel. A
    fraction ``inactive`` of the pixels (random) gets zigzag teeth instead of a facet.
    """
    rng = np.random.default_rng(seed)
    rows = []
    zt = 0.0
    s0 = mean_shift * z_h
    for r in range(height_px):
        shifts = s0 + rng.uniform(-0.3, 0.3, width_px) * pixel_size
        active = rng.uniform(size=width_px) >= inactive
        row, _, z = prism_row(shifts, pixel_size=pixel_size, z_h=z_h, row=r,
                              y_centre=(height_px / 2 - r - 0.5) * pixel_size,
                              height=pixel_size, x_offset=-s0, active=active)
        rows.append(row)
        zt = max(zt, z)
    out = []
    for row in rows:  # all rows to the same top height
        v = row.vertices.copy()
        v[-2:, 1] = zt
        out.append(RowProfile(row.row, v, row.segment_kind, row.segment_pixel, row.y_min,
                              row.y_max))
    return LensGeometry(tuple(out), zt)


def zigzag_strip(teeth=6, pitch=1e-3, z_valley=0.21, thickness=2e-3, height=1e-3):
    """A strip whose whole bottom is 45° teeth pointing down (the light-blocking fill)."""
    x0 = -teeth * pitch / 2
    verts, kinds = [], []
    for t in range(teeth):
        verts.append((x0 + t * pitch, z_valley))
        kinds.append(SEG_ZIGZAG)
        verts.append((x0 + (t + 0.5) * pitch, z_valley - pitch / 2))
        kinds.append(SEG_ZIGZAG)
    zt = z_valley + thickness
    verts += [(-x0, z_valley), (-x0, zt), (x0, zt)]
    kinds += [SEG_SIDE, SEG_TOP, SEG_SIDE]
    r = _row(0, verts, kinds, [-1] * len(verts), -height / 2, height / 2)
    return LensGeometry((r,), zt)


# ---- the geometries themselves are valid outlines -------------------------------------


def _check(g):
    for r in g.rows:
        assert r.area > 0, "outline must be counter-clockwise"
        assert len(r.vertices) == len(r.segment_kind) == len(r.segment_pixel)
        assert np.isclose(r.vertices[:, 1].max(), g.z_top)
        top = np.flatnonzero(r.segment_kind == SEG_TOP)
        assert top.size == 1
        a = r.vertices[top[0]]
        b = r.vertices[(top[0] + 1) % len(r.vertices)]
        assert a[1] == b[1] == g.z_top and b[0] < a[0]  # flat, traversed right to left


def test_slab_is_valid():
    _check(slab())


def test_prism_is_valid_and_its_facet_has_the_angle():
    a = math.radians(30)
    g = prism(a)
    _check(g)
    v = g.rows[0].vertices
    e = v[0] - v[3]  # the facet, from its high left end down to the lowest point
    assert math.isclose(math.atan2(-e[1], e[0]), a, rel_tol=1e-12)


def test_prism_row_is_valid_and_alphas_reproduce_the_shifts():
    from anaglyph_caustics.optics import mean_shift

    shifts = np.array([0.02, 0.05, 0.08])
    r, alphas, zt = prism_row(shifts)
    _check(LensGeometry((r,), zt))
    np.testing.assert_allclose(mean_shift(alphas, PMMA_C, PMMA_R, 0.2, 1e-3), shifts, rtol=1e-9)
    assert np.count_nonzero(r.segment_kind == SEG_FACET) == 3
    assert r.vertices[:, 1].min() == 0.2


def test_zigzag_strip_is_valid_and_45_degrees():
    g = zigzag_strip()
    _check(g)
    v = g.rows[0].vertices
    k = g.rows[0].segment_kind
    for i in np.flatnonzero(k == SEG_ZIGZAG):
        e = v[(i + 1) % len(v)] - v[i]
        assert math.isclose(abs(e[1]), abs(e[0]), rel_tol=1e-12)


def test_synthetic_lens_is_valid():
    g = synthetic_lens(width_px=5, height_px=3, inactive=0.4)
    _check(g)
    assert [r.row for r in g.rows] == [0, 1, 2]
    kinds = np.concatenate([r.segment_kind for r in g.rows])
    assert SEG_OTHER not in kinds and SEG_ZIGZAG in kinds and SEG_FACET in kinds
    for r in g.rows:
        v = r.vertices
        e = np.roll(v, -1, axis=0) - v
        assert np.all(np.hypot(e[:, 0], e[:, 1]) > 0)
        z = r.segment_kind == SEG_ZIGZAG
        assert np.allclose(np.abs(e[z, 1]), np.abs(e[z, 0]))
        # the facets' pixels are the columns in order
        f = r.segment_pixel[r.segment_kind == SEG_FACET]
        assert np.all(np.diff(f) > 0)
