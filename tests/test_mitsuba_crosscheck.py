"""Cross-check of the photon tracer against Mitsuba 3 (testing.mitsuba).

These tests need the ``mitsuba`` extra and libLLVM 19; without them they FAIL (CI installs
both): nothing here is skipped.
"""

import math

import numpy as np
import pytest
import trimesh

from anaglyph_caustics import optics
from anaglyph_caustics.geometry_types import SEG_FACET, SEG_SIDE, SEG_TOP, LensGeometry, RowProfile
from anaglyph_caustics.materials import MATERIALS, Glasses
from anaglyph_caustics.simulation.tracer import TraceLens
from anaglyph_caustics.testing import mitsuba as mc

pytestmark = pytest.mark.mitsuba

PMMA = MATERIALS["pmma"]
GLASSES = Glasses()


ALPHA_30 = math.radians(30)


def single_prism(alpha=ALPHA_30, w=2e-3, z_h=0.2, h=1e-3):
    """One planar prism (Fig. 3): facet from (-w/2, z_h + w tan α) down to (w/2, z_h)."""
    top = z_h + w * math.tan(alpha) + 2e-3
    v = np.array([[-w / 2, z_h + w * math.tan(alpha)], [w / 2, z_h], [w / 2, top], [-w / 2, top]])
    row = RowProfile(
        0,
        v,
        np.array([SEG_FACET, SEG_SIDE, SEG_TOP, SEG_SIDE], np.int8),
        np.array([0, -1, -1, -1], np.int32),
        -h / 2,
        h / 2,
    )
    return LensGeometry((row,), top)


def fresnel_unpolarised(cos_i, n1, n2):
    """Closed-form unpolarised Fresnel reflectance (Born & Wolf §1.5.2)."""
    sin_t = n1 / n2 * math.sqrt(1 - cos_i**2)
    if sin_t >= 1:
        return 1.0
    cos_t = math.sqrt(1 - sin_t**2)
    rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
    rp = (n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)
    return 0.5 * (rs * rs + rp * rp)


def test_extruded_solid_is_closed_with_outward_normals():
    g = single_prism()
    v, f = mc.extrude_rows(g)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume == pytest.approx(g.rows[0].area * g.rows[0].height, rel=1e-12)


def test_mitsuba_single_prism_lands_where_eqs_1_to_5_say():
    """Mitsuba's own refraction and Fresnel against the closed forms of the paper."""
    alpha, w, z_h = math.radians(30), 2e-3, 0.2
    g = single_prism(alpha, w, z_h)
    n = 100_000
    cent = {}
    for lam in (GLASSES.wavelength_red, GLASSES.wavelength_cyan):
        idx = float(PMMA.refractive_index(lam))
        ph = mc.trace_mitsuba(g, idx, photons=n, seed=3, sun_diameter=0.0, mesh=mc.extrude_rows(g))
        rows, cols = mc.label_exits(g, ph.exit_point)
        ok = ph.direct & (cols == 0)
        # Eqs. 1-2: exit angle asin(n sin α), deflection δ = asin(n sin α) - α; the light
        # leaves the facet uniformly over its width, at mean height z_h + (w/2) tan α
        delta = math.asin(idx * math.sin(alpha)) - alpha
        x_closed = (z_h + 0.5 * w * math.tan(alpha)) * math.tan(delta)
        # standard error of the mean exit x: w / sqrt(12 N)
        assert abs(ph.landing[ok, 0].mean() - x_closed) < 5 * w / math.sqrt(12 * ok.sum())
        cent[lam] = ph.landing[ok, 0].mean()
        # Fresnel: in at the top (normal incidence), out through the facet at incidence α
        t = (1 - fresnel_unpolarised(1.0, 1.0, idx)) * (
            1 - fresnel_unpolarised(math.cos(alpha), idx, 1.0)
        )
        assert abs(ok.sum() / n - t) < 5 * math.sqrt(t * (1 - t) / n)
    n_c, n_r, _ = GLASSES.indices(PMMA)
    d_eq = optics.disparity(alpha, n_c, n_r, z_h, w)  # Eqs. 1-4 at the facet centre's height
    d_mi = cent[GLASSES.wavelength_cyan] - cent[GLASSES.wavelength_red]
    assert d_mi == pytest.approx(d_eq, rel=2e-3)


def test_label_exits_picks_the_facet_under_the_point():
    g = single_prism()
    r = g.rows[0]
    a, b = r.vertices[0], r.vertices[1]
    pts = np.array(
        [
            [*(0.3 * a + 0.7 * b)[:1], 0.0, (0.3 * a + 0.7 * b)[1]],  # on the facet
            [a[0] + 1e-4, 0.0, g.z_top],  # on the top
            [0.0, 5e-3, 0.2],  # outside the row in y
        ]
    )
    rows, cols = mc.label_exits(g, pts)
    assert rows.tolist() == [0, -1, -1] and cols.tolist() == [0, -1, -1]


@pytest.fixture(scope="module")
def circle_lens():
    from anaglyph_caustics import design as D
    from anaglyph_caustics import examples
    from anaglyph_caustics import geometry as G
    from anaglyph_caustics.parameters import DesignParameters, Setup

    inten, cue, _ = examples.load_example("circle", width=12)
    # a 5 cm screen distance keeps the lens narrow, so most photons meet a facet
    des = D.design(inten, cue, DesignParameters(setup=Setup(screen_distance=0.05)))
    geo = G.build_geometry(des, G.GeometryParameters())
    return des, geo


def test_tracer_agrees_with_mitsuba_on_the_circle_lens(circle_lens):
    des, geo = circle_lens
    r = mc.crosscheck(
        TraceLens.from_design(des, geo),
        photons=1_000_000,
        seed=7,
        sun_diameter=0.0,
        side_faces="glued",
    )
    assert r["mesh_source"] == "exchange.mesh.lens_solid"  # the exported solid
    assert min(r["intensity_correlation"]) >= 0.99
    assert r["compared_pixels"] == int(des.active.sum())
    assert r["disparity_difference_max"] <= 0.02
    # both see the same disparity field: it is not trivially zero
    assert r["disparity_range_m"] > 1e-4
    np.testing.assert_allclose(
        r["disparity_mitsuba"], r["disparity_ours"], atol=0.02 * r["disparity_range_m"]
    )


def test_missing_mitsuba_is_a_one_line_input_error(monkeypatch):
    import sys

    from anaglyph_caustics.errors import InputError

    monkeypatch.setitem(sys.modules, "mitsuba", None)  # as if not installed
    with pytest.raises(InputError, match=r"pip install 'anaglyph-caustics\[mitsuba\]'") as e:
        mc.load_mitsuba()
    assert "\n" not in str(e.value)
