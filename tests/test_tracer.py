"""The tracer's interface: parameters, conservation, reproducibility, screens, errors."""


import math

import numba
import numpy as np
import pytest
from test_tracer_geometries import PMMA, PMMA_C, PMMA_R, prism, slab, synthetic_lens

from anaglyph_caustics import optics
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.spectra import FilterCurve, solar_irradiance
from anaglyph_caustics.simulation.tracer import (
    DEFAULT_CHANNEL_NAMES,
    MARGIN_PIXELS,
    TraceLens,
    default_channels,
    trace,
    wavelength_grid,
)

PX = 1e-3


def run(geometry, width_px, height_px, z_h=0.2, channels=None, **kw):
    params = SimulationParameters(**kw)
    px = (np.arange(width_px) + 0.5 - width_px / 2) * PX
    py = (height_px / 2 - np.arange(height_px) - 0.5) * PX
    return trace(TraceLens(geometry, PMMA, px, py, PX, PX, z_h), params, channels=channels)


@pytest.fixture(scope="module")
def lens_run():
    g = synthetic_lens(width_px=12, height_px=3)
    return g, run(g, 12, 3, photons=120_000, seed=3, batch_size=50_000,
                  screen_distances=(0.18, 0.2, 0.25))


# ---- parameters -----------------------------------------------------------------------


def test_parameters_defaults_and_round_trip():
    p = SimulationParameters()
    assert p.photons == 20_000_000 and p.max_bounces == 32 and p.supersample == 2
    assert p.sun_diameter == pytest.approx(9.30e-3, abs=1e-5)
    assert p.wavelength_range == (400e-9, 700e-9) and p.side_faces == "sheet"
    q = SimulationParameters(
        photons=10, seed=4, wavelengths=(500e-9,), screen_distances=(0.1, 0.3),
        filter_red=FilterCurve((500e-9, 700e-9), (0.0, 1.0), "r"), ripple_amplitude=1e-6,
    )
    d = q.to_dict()
    assert SimulationParameters.from_dict(d) == q
    import json

    json.dumps(d)


@pytest.mark.parametrize(
    "kw, word",
    [
        (dict(photons=0), "photons"),
        (dict(photons=1.5), "photons"),
        (dict(seed=-1), "seed"),
        (dict(sun_diameter=0.533), "sun diameter"),
        (dict(sun_diameter=-1e-3), "sun diameter"),
        (dict(spectrum="moon"), "spectrum"),
        (dict(wavelength_range=(400, 700)), "wavelength range"),
        (dict(wavelengths=(550,)), "wavelengths"),
        (dict(wavelengths=()), "wavelengths"),
        (dict(side_faces="open"), "side faces"),
        (dict(max_bounces=1), "max bounces"),
        (dict(supersample=0), "supersample"),
        (dict(screen_distances=(0.2, -0.1)), "screen distances"),
        (dict(edge_radius=-1e-4), "edge radius"),
        (dict(ripple_period=0.0), "ripple period"),
        (dict(batch_size=0), "batch size"),
        (dict(filter_cyan="wratten"), "filter_cyan"),
        (dict(ghost_light="no"), "ghost_light"),
    ],
)
def test_bad_parameters_raise_input_error(kw, word):
    with pytest.raises(InputError, match=word):
        SimulationParameters(**kw)


def test_wavelength_grid_and_default_channels():
    p = SimulationParameters()
    g = wavelength_grid(p)
    assert g.size == 301 and g[0] == pytest.approx(400e-9) and g[-1] == pytest.approx(700e-9)
    np.testing.assert_allclose(np.diff(g), 1e-9, rtol=1e-9)
    names, table = default_channels(p, g)
    assert names == DEFAULT_CHANNEL_NAMES and table.shape == (6, 301)
    assert np.all(table[0] == 1.0)
    # ȳ peaks at 555 nm; the red filter is closed at 500 nm, the cyan one at 650 nm
    assert g[np.argmax(table[2])] == pytest.approx(555e-9)
    assert table[4, 100] == 0.0 and table[5, 250] < 0.01
    mono = SimulationParameters(wavelengths=(486.1e-9, 656.3e-9))
    np.testing.assert_array_equal(wavelength_grid(mono), [486.1e-9, 656.3e-9])


# ---- conservation ---------------------------------------------------------------------


def test_counts_conserve_photons_exactly(lens_run):
    _, res = lens_run
    total = res.to_screen_direct + res.to_screen_ghost + res.returned_up + res.lost_side
    assert res.emitted == total + res.stray_max_bounces == 120_000
    assert res.to_screen_direct > 0.5 * res.emitted  # a working lens
    assert res.to_screen_ghost > 0 and res.returned_up > 0


def test_energies_conserve(lens_run):
    g, res = lens_run
    e = res.energy_per_photon
    # the emitted power is the irradiance over the top area
    assert e * res.emitted == pytest.approx(res.irradiance * res.top_area, rel=1e-12)
    assert res.irradiance == pytest.approx(solar_irradiance((400e-9, 700e-9)))
    widths = [np.ptp(r.vertices[:, 0]) * r.height for r in g.rows]
    assert res.top_area == pytest.approx(sum(widths), rel=1e-12)
    # every photon that reached a screen within the grid deposited exactly e (energy
    # channel); the lens throws its light inside the image, so nothing is missed on the
    # design screen
    on_grid = res.images[1, ..., 0].sum() / e
    assert on_grid == pytest.approx(res.to_screen, abs=0.002 * res.to_screen)
    # direct photons' label moments carry exactly their energy, on every screen
    for s in range(3):
        assert res.label_moments[s, :, :, 0, 0].sum() / e == pytest.approx(res.to_screen_direct)


def test_without_ghost_light_the_images_hold_the_direct_light_alone(lens_run):
    g, res = lens_run
    nog = run(g, 12, 3, photons=120_000, seed=3, batch_size=50_000,
              screen_distances=(0.18, 0.2, 0.25), ghost_light=False)
    # the same photons: counts, energy-weighted fates and the facet-labelled moments
    for k in ("emitted", "to_screen_direct", "to_screen_ghost", "returned_up"):
        assert getattr(nog, k) == getattr(res, k)
    for k, v in res.weighted_fates.items():
        assert nog.weighted_fates[k] == pytest.approx(v, rel=1e-12)
    np.testing.assert_array_equal(nog.label_moments, res.label_moments)
    # the images: only the direct photons' energy, which the labelled moments also hold,
    # and nowhere more light than with the ghosts
    e = res.energy_per_photon
    for s in range(3):
        assert nog.images[s, ..., 0].sum() / e == pytest.approx(res.to_screen_direct,
                                                                abs=0.002 * res.to_screen)
        assert nog.images[s, ..., 0].sum() == pytest.approx(
            res.label_moments[s, :, :, 0, 0].sum(), rel=0.002)
    removed = (res.images[1, ..., 0].sum() - nog.images[1, ..., 0].sum()) / e
    assert removed == pytest.approx(res.to_screen_ghost, abs=0.002 * res.to_screen)
    assert np.all(nog.images <= res.images)


def test_channels_are_weighted_sums(lens_run):
    _, res = lens_run
    img = res.images[1]
    assert res.channel_names == DEFAULT_CHANNEL_NAMES
    # energy ≥ filtered energies (T ≤ 1); Y is the energy weighted by ȳ ≤ 1
    assert np.all(img[..., 4] <= img[..., 0] + 1e-18)
    assert np.all(img[..., 5] <= img[..., 0] + 1e-18)
    assert np.all(img[..., 2] <= img[..., 0] * 1.0000001 + 1e-18)
    assert np.all(res.label_moments[..., 1, 0] <= res.label_moments[..., 0, 0] + 1e-18)


def test_custom_channel_table_selects_wavelengths():
    # one pass, two wavelengths: identity channels separate them exactly
    p = dict(photons=20_000, sun_diameter=0.0, wavelengths=(486.1e-9, 656.3e-9))
    res = run(slab(), 1, 1, channels={"c": [1.0, 0.0], "r": [0.0, 1.0]}, **p)
    assert res.channel_names == ("c", "r")
    img = res.images[0]
    sc, sr = img[..., 0].sum(), img[..., 1].sum()
    assert sc / (sc + sr) == pytest.approx(0.5, abs=0.02)
    # the two channels hold every photon on the screen once
    e = res.energy_per_photon
    assert (img.sum() / e) == pytest.approx(res.to_screen)
    with pytest.raises(InputError, match="channels"):
        run(slab(), 1, 1, channels=np.ones((2, 5)), **p)


# ---- reproducibility -------------------------------------------------------------------


def test_same_seed_same_bytes_whatever_threads_and_batches():
    g = synthetic_lens(width_px=6, height_px=2)
    kw = dict(photons=30_000, seed=11, screen_distances=(0.18, 0.2, 0.22))
    a = run(g, 6, 2, batch_size=30_000, **kw)
    b = run(g, 6, 2, batch_size=7_000, **kw)
    old = numba.get_num_threads()
    numba.set_num_threads(1)  # other screen groups and grid stripes in the binning
    try:
        c = run(g, 6, 2, batch_size=30_000, **kw)
    finally:
        numba.set_num_threads(old)
    for other in (b, c):
        assert a.images.tobytes() == other.images.tobytes()
        assert a.label_moments.tobytes() == other.label_moments.tobytes()
        assert a.to_screen_ghost == other.to_screen_ghost
    d = run(g, 6, 2, batch_size=30_000, **{**kw, "seed": 12})
    assert a.images.tobytes() != d.images.tobytes()


# ---- screens ---------------------------------------------------------------------------


def test_screens_are_consistent_with_straight_lines(lens_run):
    _, res = lens_run
    s = res.screen_distances
    np.testing.assert_allclose(res.screen_z, 0.2 - s)
    m = res.label_moments[..., 0, :]
    has = m[0, ..., 0] > 0
    x = m[..., 1][:, has] / m[..., 0][:, has]
    y = m[..., 2][:, has] / m[..., 0][:, has]
    # each label's centroid moves on a straight line through the three screens
    for c in (x, y):
        slope_a = (c[1] - c[0]) / (s[1] - s[0])
        slope_b = (c[2] - c[1]) / (s[2] - s[1])
        np.testing.assert_allclose(slope_a, slope_b, rtol=1e-6, atol=1e-9)
    # all photons deposit the same total energy on each screen's labels
    np.testing.assert_allclose(m[..., 0].sum(axis=(1, 2)), m[0, ..., 0].sum(), rtol=1e-12)


def test_grid_extent_and_shape():
    res = run(slab(), 3, 2, photons=1_000, supersample=3)
    mg = MARGIN_PIXELS
    assert res.grid_shape == ((2 + 2 * mg) * 3, (3 + 2 * mg) * 3)
    assert res.images.shape == (1,) + res.grid_shape + (6,)
    assert res.label_moments.shape == (1, 2, 3, 3, 4)
    x0, x1, y0, y1 = res.extent
    assert x0 == pytest.approx(-1.5e-3 - mg * PX) and x1 == pytest.approx(1.5e-3 + mg * PX)
    assert y0 == pytest.approx(-1e-3 - mg * PX) and y1 == pytest.approx(1e-3 + mg * PX)
    assert res.bin_size == pytest.approx((PX / 3, PX / 3))
    assert res.photons_per_second > 0 and res.elapsed_s > 0


def test_max_bounces_turns_long_paths_into_stray():
    # with 2 interactions allowed, a photon reflected at the slab's bottom needs a third
    res = run(slab(), 1, 1, photons=50_000, sun_diameter=0.0, wavelengths=(550e-9,),
              max_bounces=2)
    n = float(PMMA.refractive_index(550e-9))
    r = ((n - 1) / (n + 1)) ** 2
    expect = (1 - r) * r
    assert res.stray_max_bounces / res.emitted == pytest.approx(expect, rel=0.1)
    assert res.to_screen_ghost == 0


# ---- bad input -------------------------------------------------------------------------


def test_bad_trace_input_raises_input_error():
    p = SimulationParameters(photons=10)
    g = slab()
    kw = dict(material=PMMA, pixel_x=[0.0], pixel_y=[0.0], pixel_size=PX, pixel_height=PX,
              screen_distance=0.2)
    with pytest.raises(InputError, match="Lens or a tracer.TraceLens"):
        trace("lens", p)
    with pytest.raises(InputError, match="LensGeometry"):
        trace(TraceLens("lens", **kw), p)
    with pytest.raises(InputError, match="material"):
        trace(TraceLens(g, **{**kw, "material": "pmma"}), p)
    with pytest.raises(InputError, match="screen distance"):
        trace(TraceLens(g, **{**kw, "screen_distance": 0.0}), p)
    with pytest.raises(InputError, match="image"):
        trace(TraceLens(synthetic_lens(4, 1), **kw), p)  # facets for 4 columns, 1 pixel
    from anaglyph_caustics.geometry_types import LensGeometry, RowProfile

    r = g.rows[0]
    cw = RowProfile(0, r.vertices[::-1].copy(), r.segment_kind, r.segment_pixel, r.y_min, r.y_max)
    with pytest.raises(InputError, match="counter-clockwise"):
        trace(TraceLens(LensGeometry((cw,), g.z_top), **kw), p)


def test_facet_without_pixel_gives_unlabelled_direct_light():
    from anaglyph_caustics.geometry_types import LensGeometry, RowProfile

    r = slab().rows[0]
    pix = r.segment_pixel.copy()
    pix[:] = -1
    g = LensGeometry((RowProfile(0, r.vertices, r.segment_kind, pix, r.y_min, r.y_max),),
                     slab().z_top)
    res = run(g, 2, 1, photons=5_000)
    assert res.to_screen_direct > 0.9 * res.emitted
    assert np.all(res.label_moments == 0)  # nothing written anywhere, in particular not
    # to the last column by a wrapped -1 index


def test_progress_bar_runs(capsys):
    p = SimulationParameters(photons=3_000, batch_size=1_000)
    res = trace(TraceLens(slab(), PMMA, [0.0], [0.0], PX, PX, 0.2), p, progress=True)
    assert res.emitted == 3_000
    assert "3.00k/3.00k" in capsys.readouterr().err


def test_grid_keeps_the_whole_image_on_every_screen_of_a_parallax_sequence():
    # a 35° prism sends its light ≈ 0.44 z sideways: on a screen 20 % farther the spot
    # moves by ≈ 18 mm, far beyond the fixed margin; the grid must widen to keep it
    a = math.radians(35.0)
    shift = optics.mean_shift(a, PMMA_C, PMMA_R, 0.2, 1e-3)  # lands on pixel 0 at x = 0
    g = prism(a, width=1e-3, z_h=0.2, x_centre=-shift)
    res = run(g, 1, 1, photons=20_000, seed=1, sun_diameter=0.0,
              screen_distances=(0.16, 0.2, 0.24))
    on_grid = res.images[..., 0].sum(axis=(1, 2))
    assert on_grid[1] > 0
    np.testing.assert_allclose(on_grid, on_grid[1], rtol=1e-12)
    assert res.grid_shape[0] == (1 + 2 * MARGIN_PIXELS) * res.params.supersample
    assert res.grid_shape[1] > res.grid_shape[0]  # widened in x only
