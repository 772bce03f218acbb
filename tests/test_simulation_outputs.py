"""Colour conversion, exposure, the simulation folder and metrics.json (simulation.colour/run)."""

import json
import math
from types import SimpleNamespace

import colour
import imageio.v3 as iio
import numpy as np
import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.geometry_types import SEG_FACET, SEG_SIDE, SEG_TOP, LensGeometry, RowProfile
from anaglyph_caustics.materials import get_material
from anaglyph_caustics.simulation import colour as col
from anaglyph_caustics.simulation import run
from anaglyph_caustics.simulation.parameters import SimulationParameters

CMFS = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]


# ---------------------------------------------------------------- colour


def test_spectrum_to_xyz_matches_colour_science_integration():
    sd = colour.SDS_ILLUMINANTS["D65"].copy().align(colour.SpectralShape(380, 780, 1))
    ours = col.spectrum_to_xyz(sd.wavelengths * 1e-9, sd.values) * 1e9  # per nm
    ref = colour.sd_to_XYZ(sd, CMFS.copy().align(sd.shape), k=1, method="Integration")
    np.testing.assert_allclose(ours, ref, rtol=2e-3)


def test_cmfs_are_the_cie_table():
    wl = np.array([450.0, 555.0, 600.0]) * 1e-9
    np.testing.assert_allclose(col.cmfs(wl), CMFS[[450, 555, 600]], rtol=1e-12)
    assert np.all(col.cmfs([300e-9, 900e-9]) == 0.0)


def test_d65_spectrum_renders_white_and_sunlight_renders_white_when_adapted():
    wl = np.arange(380, 781, 1.0) * 1e-9
    d65 = np.interp(
        wl * 1e9, colour.SDS_ILLUMINANTS["D65"].wavelengths, colour.SDS_ILLUMINANTS["D65"].values
    )
    xyz = col.spectrum_to_xyz(wl, d65)
    rgb = col.xyz_to_srgb(xyz[None, None], xyz, adapt=False)[0, 0]
    np.testing.assert_allclose(rgb, 1.0, atol=0.01)
    # the ASTM sun is not D65, but the adapted rendering makes it white
    from colour.plotting.datasets.astm_g_173 import SD_ASTMG173_DIRECT_CIRCUMSOLAR as sun

    s = np.interp(wl * 1e9, sun.wavelengths, sun.values)
    xs = col.spectrum_to_xyz(wl, s)
    raw = col.xyz_to_srgb(0.5 * xs[None, None], xs, adapt=False)[0, 0]
    ad = col.xyz_to_srgb(0.5 * xs[None, None], xs, adapt=True)[0, 0]
    grey = col.grey_to_srgb(0.5)
    np.testing.assert_allclose(ad, grey, atol=2e-3)
    assert np.ptp(raw) > 10 * np.ptp(ad)


def test_grey_transfer_is_srgb_and_anaglyph_layout():
    v = np.linspace(0, 1, 11)
    np.testing.assert_allclose(
        col.grey_to_srgb(v), colour.cctf_encoding(v, function="sRGB"), atol=1e-9
    )
    r = np.array([[0.2, 1.0]])
    c = np.array([[0.0, 0.5]])
    a = col.anaglyph(r, c)
    np.testing.assert_allclose(a[..., 0], col.grey_to_srgb(r))
    np.testing.assert_allclose(a[..., 1], col.grey_to_srgb(c))
    np.testing.assert_allclose(a[..., 2], col.grey_to_srgb(c))
    with pytest.raises(InputError):
        col.anaglyph(r, np.zeros((2, 2)))


def test_gif_is_deterministic_and_png_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.random((8, 10, 3)) for _ in range(4)]
    col.write_gif(tmp_path / "a.gif", frames, duration_s=0.2)
    col.write_gif(tmp_path / "b.gif", frames, duration_s=0.2)
    assert (tmp_path / "a.gif").read_bytes() == (tmp_path / "b.gif").read_bytes()
    back = iio.imread(tmp_path / "a.gif", index=None)
    assert back.shape[0] == 4
    meta = iio.immeta(tmp_path / "a.gif")
    assert meta["duration"] == 200
    col.write_png(tmp_path / "x.png", frames[0])
    np.testing.assert_array_equal(iio.imread(tmp_path / "x.png"), col.to_uint8(frames[0]))


def test_gif_shares_one_palette_exact_for_few_colours(tmp_path):
    # 2 frames of 4 × 5 blocks (6 × 6 px) of 40 distinct colours in all: fewer than the
    # palette holds, so every pixel must come back exactly, in each frame
    rng = np.random.default_rng(1)
    colours = rng.integers(0, 256, size=(2, 4, 5, 3)).astype(float) / 255.0
    frames = [np.repeat(np.repeat(c, 6, axis=0), 6, axis=1) for c in colours]
    col.write_gif(tmp_path / "a.gif", frames + frames[:1], duration_s=0.1)
    back = iio.imread(tmp_path / "a.gif", index=None)[..., :3]
    assert back.shape == (3, 24, 30, 3)
    for got, want in zip(back, frames + frames[:1], strict=True):
        np.testing.assert_array_equal(got, col.to_uint8(want))
    with pytest.raises(InputError):
        col.write_gif(tmp_path / "b.gif", [np.zeros((4, 4, 3)), np.zeros((5, 4, 3))])


# ---------------------------------------------------------------- a fake traced lens


def one_row_geometry(w=2e-3, alpha=None, z_h=0.2):
    """Three prisms in one row (pixel columns 0, 1, 2)."""
    alpha = math.radians(30) if alpha is None else alpha
    top = z_h + w * math.tan(alpha) + 1e-3
    xs = np.array([-1.5, -0.5, 0.5, 1.5]) * w
    v = [(xs[0], z_h + w * math.tan(alpha))]
    kind, pix = [], []
    for k in range(3):
        v.append((xs[k + 1], z_h))
        kind.append(SEG_FACET)
        pix.append(k)
        if k < 2:
            v.append((xs[k + 1], z_h + w * math.tan(alpha)))
            kind.append(SEG_SIDE)
            pix.append(-1)
    v += [(xs[-1], top), (xs[0], top)]
    kind += [SEG_SIDE, SEG_TOP, SEG_SIDE]
    pix += [-1, -1, -1]
    row = RowProfile(
        0, np.array(v), np.array(kind, np.int8), np.array(pix, np.int32), -0.5e-3, 0.5e-3
    )
    return LensGeometry((row,), top)


def fake_design(H=1, W=3, z_h=0.2):
    active = np.ones((H, W), bool)
    # max_angle, the setup's screen distance and the indices: Eq. 11's normaliser falls back
    # on the reach at α_max for a target disparity zero everywhere
    return SimpleNamespace(
        params=SimpleNamespace(
            overall_intensity=1.0, max_angle=0.6, material=get_material("pmma"),
            setup=SimpleNamespace(pixel_size=1e-3, pixel_height=1e-3, screen_distance=z_h),
        ),
        n_cyan=1.49,
        n_red=1.48,
        screen_distance=z_h,
        pixel_x=(np.arange(W) + 0.5 - W / 2) * 1e-3,
        pixel_y=(H / 2 - np.arange(H) - 0.5) * 1e-3,
        target_intensity=np.full((H, W), 1.0),
        designed_intensity=np.full((H, W), 0.9),
        target_disparity=np.array([[1e-3, 2e-3, -1e-3]]),
        designed_disparity=np.array([[1e-3, 2e-3, -1e-3]]),
        designed_parallax=np.array([[0.1, 0.2, -0.1]]),
        active=active,
        # the prisms (for the dispersed ideal views): angles of that disparity's sign
        alpha=np.array([[0.5, 0.55, -0.5]]),
        prism_width=np.full((H, W), 0.8e-3),
    )


def fake_result(params, sun_lit=True):
    """A TraceResult-like object whose screen is lit exactly like the direct sun."""
    S = len(params.screen_distances)
    hs, ws = 4, 6
    extent = (-3e-3, 3e-3, -2e-3, 2e-3)  # bins of 1 mm x 1 mm
    emitted, e = 1_000_000, 2e-9
    area = 6e-3 * 1e-3  # emission area
    # independent per-channel mean weights: equal shares of the two wavelengths
    wl = np.array(params.wavelengths)
    T_red = np.where(
        wl < 575e-9, 0.0, 0.87
    )  # Wratten #25 shape at 500 / 650 nm (the only ones used)
    T_cyan = np.interp(wl * 1e9, [480, 500, 515], [0.53, 0.48, 0.39])
    cm = CMFS[[int(round(v * 1e9)) for v in wl]]
    mean = np.array([1.0, *cm.mean(axis=0), T_red.mean(), T_cyan.mean()])
    sun_bin = emitted * e / area * 1e-6 * mean
    images = (
        np.broadcast_to(sun_bin, (S, hs, ws, 6)).copy() if sun_lit else np.zeros((S, hs, ws, 6))
    )
    # labelled moments: every pixel gets 1/3 of the energy; red at x, cyan at x + d
    H, W = 1, 3
    lm = np.zeros((S, H, W, 3, 4))
    d = np.array([1e-3, 2e-3, -1e-3])
    par = np.array([0.1, 0.2, -0.1])
    for s, z in enumerate(params.screen_distances):
        for c in range(W):
            E = emitted * e / 3
            xr = (c - 1) * 1e-3 + par[c] * z
            xc = xr + d[c]
            half = E / 2
            red = np.array([half, half * xr, 0.0, half * xr * xr])
            cyan = np.array([half, half * xc, 0.0, half * xc * xc])
            lm[s, 0, c, 0] = red + cyan
            lm[s, 0, c, 1] = red
            lm[s, 0, c, 2] = cyan
    return SimpleNamespace(
        params=params,
        screen_distances=np.array(params.screen_distances),
        extent=extent,
        grid_shape=(hs, ws),
        images=images,
        channel_names=("energy", "X", "Y", "Z", "red", "cyan"),
        label_moments=lm,
        emitted=emitted,
        to_screen_direct=900_000,
        to_screen_ghost=30_000,
        returned_up=50_000,
        lost_side=15_000,
        stray_max_bounces=5_000,
        energy_per_photon=e,
        top_area=area,
        wavelength_grid=wl,
        elapsed_s=0.5,
        photons_per_second=2e6,
    )


@pytest.fixture()
def traced():
    params = SimulationParameters(
        photons=1_000_000,
        wavelengths=(500e-9, 650e-9),
        screen_distances=run.default_screen_distances(0.2),
    )
    return params, fake_result(params), fake_design(), one_row_geometry()


def test_default_screens_include_the_design_distance():
    z = run.default_screen_distances(0.2)
    assert len(z) == 9 and z[0] == pytest.approx(0.16) and z[-1] == pytest.approx(0.24)
    assert z[4] == pytest.approx(0.2)
    assert run.with_design_screen((0.3, 0.1), 0.2) == (0.1, 0.2, 0.3)
    assert run.with_design_screen(z, 0.2) == tuple(sorted(z))


def test_direct_sun_renders_white_and_views_one(traced):
    params, result, design, geometry = traced
    ref = run.sun_reference(params)["mean_weight"]
    images, arrays, metrics = run.analyse(result, design, geometry)
    # the bins get exactly what the direct sun gives: Y = 1, white; views = 1
    np.testing.assert_allclose(images["caustic"], 1.0, atol=2e-3)
    np.testing.assert_allclose(images["view_red"], 1.0, atol=1e-9)
    np.testing.assert_allclose(images["view_cyan"], 1.0, atol=1e-9)
    assert ref[4] == pytest.approx(0.435, abs=0.01)  # T_red: 0 at 500 nm, 0.87 at 650 nm
    # Kish's fraction E[T]^2/E[T^2] of the red filter over the two lines: 1/2
    assert run.sun_reference(params)["filter_sample_fraction"][0] == pytest.approx(0.5, abs=1e-3)
    # half the light: a mid grey of the sRGB curve
    result.images *= 0.5
    images, _, _ = run.analyse(result, design, geometry)
    np.testing.assert_allclose(images["caustic"], col.grey_to_srgb(0.5), atol=3e-3)
    assert len(images["parallax_frames"]) == 2 * 9 - 2


def test_metrics_content(traced):
    params, result, design, geometry = traced
    _, arrays, m = run.analyse(result, design, geometry)
    assert m["photons"]["emitted"] == 1_000_000
    assert m["light_throughput"] == pytest.approx(0.93)
    assert m["stray_light_fraction"] == pytest.approx((30_000 + 15_000 + 5_000) / 1e6)
    # each pixel gets 1/3 of all energy over a 1 mm x 1 mm patch of a 6 mm^2 top: I = 2
    np.testing.assert_allclose(arrays["measured_intensity"], 2.0)
    np.testing.assert_allclose(arrays["measured_disparity"], [[1e-3, 2e-3, -1e-3]], atol=1e-15)
    np.testing.assert_allclose(arrays["measured_parallax"], [[0.1, 0.2, -0.1]], atol=1e-9)
    assert m["disparity_error_design_fraction_of_range"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert m["intensity_error_design"]["mean"] == pytest.approx(1.1)
    assert m["parallax"]["measured_vs_designed_slope"] == pytest.approx(1.0)
    assert m["screens"]["design_index"] == 4
    assert m["parameters"] == params.to_dict()
    assert m["tracer"]["photons_per_second"] == 2e6
    json.dumps(m, allow_nan=False)  # strict JSON


def test_material_floor_only_when_asked(traced):
    # the material floor (the matcher on dispersed ideal views) is a diagnostic: its
    # figures and maps are in the screen section only with material_floor=True
    params, result, design, geometry = traced
    _, arrays, m = run.analyse(result, design, geometry)
    assert "disparity_floor_dispersed_fraction_of_range" not in m["screen"]
    assert not any(k.startswith("screen_dispersed") for k in arrays)
    result.params = params.replace(material_floor=True)
    _, arrays, m = run.analyse(result, design, geometry)
    floor = m["screen"]["disparity_floor_dispersed_fraction_of_range"]
    assert set(floor) >= {"mean", "p95", "max", "count"}
    assert arrays["screen_dispersed_red"].shape == arrays["screen_ideal_red"].shape
    assert m["parameters"]["material_floor"] is True
    with pytest.raises(InputError, match="material_floor"):
        params.replace(material_floor="yes")


def test_direct_light_only_is_recorded_and_said_in_the_report():
    from anaglyph_caustics.report.html import _ghost_note

    p = SimulationParameters(ghost_light=False)
    d = p.to_dict()
    assert d["ghost_light"] is False and SimulationParameters.from_dict(d) == p
    assert SimulationParameters.from_dict({**d, "ghost_light": True}).ghost_light
    assert "Direct light only" in _ghost_note({"parameters": d})
    assert _ghost_note({"parameters": SimulationParameters().to_dict()}) == ""


def test_simulation_folder_written_and_replaced_atomically(traced, tmp_path, monkeypatch):
    params, result, design, geometry = traced
    result.images *= np.linspace(0.2, 0.6, 9)[:, None, None, None]  # frames differ
    images, arrays, metrics = run.analyse(result, design, geometry)
    out = run.write_simulation_folder(
        tmp_path, images, arrays, metrics, screen_image=result.images[4]
    )
    sim = tmp_path / "simulation"
    expected = {
        "caustic.png",
        "view_red.png",
        "view_cyan.png",
        "anaglyph.png",
        "parallax.gif",
        "error_maps.png",
        "metrics.json",
        "measured_intensity.npy",
        "measured_disparity.npy",
        "measured_parallax.npy",
        "screen_image.npy",
    }
    assert expected <= {p.name for p in sim.iterdir()}
    assert set(out["files"]) == {p.name for p in sim.iterdir()}
    assert json.loads((sim / "metrics.json").read_text())["photons"]["emitted"] == 1_000_000
    gif = iio.imread(sim / "parallax.gif", index=None)
    assert gif.shape[0] == 16
    old = (sim / "metrics.json").read_bytes()

    # a failure half way: the old folder stays as it was, no temporary folder remains
    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(run, "_error_figure", boom)
    metrics2 = dict(metrics, light_throughput=0.5)
    with pytest.raises(RuntimeError, match="disk full"):
        run.write_simulation_folder(tmp_path, images, arrays, metrics2)
    assert (sim / "metrics.json").read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["simulation"]
    monkeypatch.undo()
    run.write_simulation_folder(tmp_path, images, arrays, metrics2)
    assert json.loads((sim / "metrics.json").read_text())["light_throughput"] == 0.5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["simulation"]


def test_missing_or_broken_lens_folder_is_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        run.simulate(tmp_path / "nope")
    with pytest.raises(InputError, match="no lens.json"):
        run.simulate(tmp_path)
    (tmp_path / "lens.json").write_text("{not json")
    with pytest.raises(InputError) as e:
        run.simulate(tmp_path)
    assert "\n" not in str(e.value)
    assert not (tmp_path / "simulation").exists()


# ---------------------------------------------------------------- end to end on a designed lens


def test_simulate_a_designed_lens_folder(tmp_path):
    from anaglyph_caustics import design as D
    from anaglyph_caustics import examples
    from anaglyph_caustics import geometry as G
    from anaglyph_caustics.exchange.lens_json import write_lens_json
    from anaglyph_caustics.parameters import DesignParameters, Setup

    inten, cue, _ = examples.load_example("circle", width=12)
    des = D.design(inten, cue, DesignParameters(setup=Setup(screen_distance=0.05)))
    geo = G.build_geometry(des, G.GeometryParameters())
    write_lens_json(tmp_path / "lens.json", des, geo)
    params = SimulationParameters(photons=400_000, seed=5, batch_size=200_000)
    m = run.simulate(tmp_path, params)
    sim = tmp_path / "simulation"
    saved = json.loads((sim / "metrics.json").read_text())
    assert saved["photons"] == m["photons"]
    assert saved["parameters"]["screen_distances_m"] == pytest.approx(
        run.default_screen_distances(0.05)
    )
    assert saved["screens"]["distances_m"][saved["screens"]["design_index"]] == pytest.approx(0.05)
    c = saved["photons"]
    assert sum(v for k, v in c.items() if k != "emitted") == c["emitted"]
    assert saved["light_throughput"] == pytest.approx(
        (c["to_screen_direct"] + c["to_screen_ghost"]) / c["emitted"]
    )
    # physics: the traced lens does what it was designed to do
    assert saved["intensity_correlation"] > 0.9
    assert saved["parallax"]["measured_vs_designed_slope"] == pytest.approx(1.0, abs=0.05)
    i = np.load(sim / "measured_intensity.npy")
    assert i.shape == des.shape
    # the screen grid: 4 pixels of margin in y; in x widened so that the farthest screen
    # of the parallax sequence keeps the whole image (tracer.trace's extent)
    shape = iio.imread(sim / "caustic.png").shape
    assert shape[0] == 2 * (12 + 8) and shape[2] == 3
    assert shape[1] >= 2 * (12 + 8) and (shape[1] // 2 - 12) % 2 == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lens.json", "lens.npz", "simulation"]


def test_a_filter_that_passes_nothing_gives_a_black_view(traced):
    params, _, design, geometry = traced
    mono = params.replace(wavelengths=(500e-9,))  # the red filter is 0 at 500 nm
    result = fake_result(mono)
    images, _, _ = run.analyse(result, design, geometry)
    assert np.all(images["view_red"] == 0.0)
    np.testing.assert_allclose(images["view_cyan"], 1.0, atol=1e-9)


def test_files_written_in_threads_are_those_of_one_thread(traced, tmp_path, request):
    # the pictures are encoded in threads beside the arrays and the screen-space metrics
    # beside the pictures: every file must have the bytes of a run without threads
    params, result, design, geometry = traced
    rng = np.random.default_rng(5)
    result.images *= rng.uniform(0.2, 1.2, result.images.shape)  # frames and views differ
    threaded = tmp_path / "threads"
    threaded.mkdir()
    run.write_outputs(threaded, *run.analyse(result, design, geometry),
                      screen_image=result.images[4])
    request.getfixturevalue("one_thread")
    serial = tmp_path / "serial"
    serial.mkdir()
    run.write_outputs(serial, *run.analyse(result, design, geometry),
                      screen_image=result.images[4])
    names = sorted(p.name for p in threaded.iterdir())
    assert names == sorted(p.name for p in serial.iterdir())
    assert {"parallax.gif", "error_maps.png", "caustic.png", "metrics.json"} <= set(names)
    for name in names:
        assert (threaded / name).read_bytes() == (serial / name).read_bytes(), name
