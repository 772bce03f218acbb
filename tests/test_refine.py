"""Traced refinement (refine.refine) and its folder records (api, cli)."""

import json
import math

import numpy as np
import pytest

from anaglyph_caustics import api, cli
from anaglyph_caustics import refine as R
from anaglyph_caustics.design import design
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.geometry import GeometryParameters, build_geometry
from anaglyph_caustics.materials import Material, get_material
from anaglyph_caustics.parameters import DesignParameters, Setup


def _circle(width=32):
    inten, cue, info = load_example("circle", width=width)
    p = DesignParameters(setup=Setup(0.2, 0.2 / width), max_disparity=4e-3)
    return design(inten, cue, p, cue_kind=info["cue_kind"])


def _off_index_pmma():
    """PMMA with every Sellmeier B 3 % larger: n ≈ +0.008, dispersion ≈ +14 % in disparity."""
    pm = get_material("pmma")
    return Material("pmma, B + 3 %", "test: a deliberately wrong index", pm.wavelength_range,
                    tuple(1.03 * b for b in pm.sellmeier_b), pm.sellmeier_c)


def test_the_shrinkage_factor():
    e = np.array([0.0, 1.0, 2.0, 1.0, -3.0])
    s = np.array([1.0, 2.0, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(R._shrink(e, s), [0.0, 0.0, 0.75, 1.0, 1 - 1 / 9])


def test_refine_parameters_are_checked():
    with pytest.raises(InputError, match="rounds"):
        R.RefineParameters(rounds=0)
    with pytest.raises(InputError, match="gain"):
        R.RefineParameters(gain=0.0)
    assert R.RefineParameters().to_dict()["rounds"] == 3


@pytest.mark.slow
def test_refinement_corrects_a_lens_of_the_wrong_index():
    des = _circle()
    gp = GeometryParameters()
    built = []

    def build(d):
        built.append(d)
        return build_geometry(d, gp)

    out = R.refine(des, build_geometry=build, material=_off_index_pmma(),
                   params=R.RefineParameters(rounds=3, photons=3_000_000, seed=5))
    first, last = out.rounds[0], out.rounds[-1]
    # the design's model does not know the index: the traced disparity is 14 % too large
    assert first["disparity_measured_vs_designed_slope"] > 1.1
    assert first["disparity_measured_vs_target_slope"] > 1.1
    assert first["disparity_error"] > 0.10
    # after the rounds the traced error is less than half, and the scale within 2 %
    best = min(out.rounds, key=lambda r: r["disparity_error"])
    assert best["disparity_error"] < 0.5 * first["disparity_error"]
    assert abs(best["disparity_measured_vs_target_slope"] - 1.0) < 0.02
    # the light lands a pixel off at first: that round corrects the intensity from the
    # facet-labelled energy, the next (its light on its pixels) from the screen views
    assert first["position_error"] > R.LANDING_TOLERANCE
    assert first["intensity_correction"] == "facet"
    assert out.rounds[1]["position_error"] < R.LANDING_TOLERANCE
    assert out.rounds[1]["intensity_correction"] == "screen"
    assert best["intensity_error"] < first["intensity_error"]
    assert R._view_corr(best) > R._view_corr(first) + 0.05
    # the design's model is still wrong by the same factor: the aims absorb it
    assert last["disparity_measured_vs_designed_slope"] > 1.1
    # every redesign went through the caller's builder, and the design that comes out
    # keeps the true targets (aims are recorded separately)
    assert len(built) >= 2 and any(out.design is d for d in built)
    np.testing.assert_array_equal(out.design.target_disparity, des.target_disparity)
    assert not np.allclose(out.aims["disparity"][des.active], des.target_disparity[des.active])
    assert [r["seed"] for r in out.rounds] == [5 + k for k in range(len(out.rounds))]


@pytest.mark.slow
def test_refinement_is_recorded_in_the_lens_folder_and_refine_command(tmp_path):
    out = tmp_path / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "16", "-o", str(out),
                     "--refine", "2", "--refine-photons", "1000000", "--quiet"]) == 0
    rec = json.loads((out / "refinement" / "refinement.json").read_text())
    # two corrections: up to three traced lenses (the first, each correction's), one kept
    assert 2 <= len(rec["rounds"]) <= 3 and rec["parameters"]["photons"] == 1_000_000
    assert sum(bool(r.get("kept")) for r in rec["rounds"]) == 1
    for r in rec["rounds"]:
        assert {"disparity_error", "disparity_error_noise", "intensity_error",
                "screen", "seed"} <= set(r)
    assert (out / "refinement" / "error_vs_round.png").stat().st_size > 1000
    aims = np.load(out / "refinement" / "aims.npz")
    assert aims["intensity"].shape == (16, 16)
    lens = json.loads((out / "lens.json").read_text())
    assert lens["refinement"]["rounds"] == len(rec["rounds"])
    run = json.loads((out / "run.json").read_text())
    assert run["parameters"]["refine"]["rounds"] == 2
    # refine LENS_DIR: designs the folder again from its own inputs, with fresh rounds
    assert cli.main(["refine", str(out), "--rounds", "1", "--photons", "1000000",
                     "--seed", "7", "--quiet"]) == 0
    rec2 = json.loads((out / "refinement" / "refinement.json").read_text())
    assert [r["seed"] for r in rec2["rounds"]] == [7, 8]
    assert (out / "rows.svg").is_file() and (out / "inputs" / "cue.npy").is_file()
    src = json.loads((out / "run.json").read_text())["source"]
    assert src["intensity_file"] == str((out / "inputs" / "intensity.npy").absolute())
    api.report(out)
    assert "traced refinement" in (out / "report.html").read_text()
    # a folder without lens.json is refused with exit code 2
    assert cli.main(["refine", str(tmp_path / "nothing"), "--quiet"]) == 2


def _offset_design(offset_px):
    """The 32-px circle with every prism's light deliberately aimed ``offset_px`` right."""
    from anaglyph_caustics.design import StoredTargets, design_from_targets

    des = _circle()
    aim = des.pixel_x[None, :] + offset_px * des.params.setup.pixel_size + 0 * des.alpha
    t = StoredTargets(des.target_intensity, des.target_disparity, des.target_parallax,
                      {k: v for k, v in des.disparity_scale.items()
                       if not k.startswith("disparity_error_")}, landing_x=aim)
    return des, design_from_targets(t, des.params)


def test_a_landing_aim_moves_the_prisms_by_eq_5_and_the_geometry_follows():
    des, off = _offset_design(0.3)
    a = des.active
    shift = 0.3 * des.params.setup.pixel_size
    # the same offsets Δx (Eq. 5) from the aim: every prism moved by the shift, angles and
    # widths untouched, where no relaxation move differs (rows relax the same way)
    np.testing.assert_allclose(off.prism_x[a] - des.prism_x[a], shift, atol=1e-12)
    np.testing.assert_allclose(off.alpha[a], des.alpha[a], atol=1e-12)
    np.testing.assert_allclose(off.landing_x[a], (des.pixel_x[None, :] + shift + 0 * des.alpha)[a])
    # the geometry solves each facet for its aim: its mean centre ray lands there
    g = build_geometry(off, GeometryParameters())
    f = g.reports["facets"]
    land = np.asarray(f["landing_x"])
    aim = off.aim_x[np.asarray(f["row"]), np.asarray(f["pixel_column"])]
    np.testing.assert_allclose(land, aim, atol=1e-9)
    with pytest.raises(InputError, match="landing"):
        from anaglyph_caustics.design import StoredTargets, design_from_targets

        bad = np.full(des.shape, np.nan)
        design_from_targets(StoredTargets(des.target_intensity, des.target_disparity,
                                          des.target_parallax, landing_x=bad), des.params)


@pytest.mark.slow
def test_refinement_corrects_a_lens_whose_light_lands_off_its_pixels():
    des, off = _offset_design(0.3)
    gp = GeometryParameters()
    out = R.refine(off, build_geometry=lambda d: build_geometry(d, gp),
                   params=R.RefineParameters(rounds=2, photons=3_000_000, seed=3))
    first = out.rounds[0]
    # the traced spots' centre lands where the lens aims, 0.3 px right of the pixels: the
    # measurement finds the offset that was put in (pixels, mean |error|)
    assert first["position_error"] == pytest.approx(0.3, abs=0.03)
    # one round moves the aims back by what it measured and the light lands on the pixels
    assert out.rounds[1]["position_error"] < 0.25 * first["position_error"]
    a = des.active
    moved = (out.aims["landing_x"] - des.pixel_x[None, :])[a] / des.params.setup.pixel_size
    assert abs(float(np.mean(moved))) < 0.05
    # and the disparity is not made worse by it
    assert out.rounds[1]["disparity_error"] < first["disparity_error"] + 3 * math.hypot(
        first["disparity_error_noise"], out.rounds[1]["disparity_error_noise"])


@pytest.mark.slow
def test_a_process_lens_refines_its_as_fabricated_outline(tmp_path):
    from anaglyph_caustics.geometry import as_fabricated
    from anaglyph_caustics.process import get_process

    des = _circle(16)
    proc = get_process("laser")
    gp = GeometryParameters().for_process(proc)
    built, traced = [], []

    def build(d):
        g = build_geometry(d, gp)
        built.append(g)
        return g

    def outline(g):
        f = as_fabricated(g, proc)
        traced.append((g, f))
        return f

    out = R.refine(des, build_geometry=build, traced_outline=outline,
                   params=R.RefineParameters(rounds=2, photons=500_000, seed=1))
    # every traced round traced the as-fabricated outline of the geometry built for it
    assert len(traced) == len(out.rounds)
    assert all(r["outline"] == "as-fabricated" for r in out.rounds)
    assert all(any(g is b for b in built) for g, _ in traced)
    # (the tool's outline is not the designed one: its concave corners are rounded)
    assert all(not np.array_equal(f.rows[0].vertices, g.rows[0].vertices) for g, f in traced)
    # and the command line does the same with --process
    folder = tmp_path / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "16", "-o", str(folder),
                     "--process", "laser", "--refine", "1", "--refine-photons", "300000",
                     "--formats", "none", "--quiet"]) == 0
    rec = json.loads((folder / "refinement" / "refinement.json").read_text())
    assert [r["outline"] for r in rec["rounds"]] == ["as-fabricated"] * 2


def _grid(des, bins_per_pixel=4):
    """Extent and shape of a screen grid around the target's pixels (2 pixels margin)."""
    sp = des.params.setup
    p = sp.pixel_size
    x0, x1 = des.pixel_x.min() - 2.5 * p, des.pixel_x.max() + 2.5 * p
    y0, y1 = des.pixel_y.min() - 2.5 * p, des.pixel_y.max() + 2.5 * p
    shape = (int(round((y1 - y0) / p * bins_per_pixel)),
             int(round((x1 - x0) / p * bins_per_pixel)))
    return (x0, x1, y0, y1), shape


def _views(des, ext, shape, sun, scale=None):
    """Ideal red and cyan views of ``des`` (its target intensity times ``scale``)."""
    import dataclasses

    from anaglyph_caustics.simulation import screen as scr

    d = des if scale is None else dataclasses.replace(
        des, target_intensity=des.target_intensity * scale)
    blur = scr.sun_blur_diameter(des.screen_distance, sun)
    return scr.ideal_views(d, ext, shape, blur_diameter=blur, views_only=True)


def test_screen_light_reads_each_pixels_light_where_its_target_puts_it():
    des = _circle()
    sun = math.radians(0.533)
    ext, shape = _grid(des)
    w = des.shape[1]
    left = np.zeros(des.shape, bool)
    left[:, : w // 2] = True
    # a lens whose left half puts 30 % too much light on the screen, dimmed and under a
    # uniform background (what the views' correlation does not see)
    red, cyan = _views(des, ext, shape, sun, scale=np.where(left, 1.3, 1.0))
    sl = R.screen_light(0.8 * red + 0.02, 0.8 * cyan + 0.02, des, ext, sun_diameter=sun)
    ratio = sl["traced"] / np.where(sl["ideal"] > 0, sl["ideal"], np.nan)
    # away from the circle's edge and the halves' boundary (the sun's blur mixes there)
    inner = des.active & (des.target_intensity > 0.5)
    inner &= np.roll(inner, 2, 1) & np.roll(inner, -2, 1) & np.roll(inner, 2, 0) & np.roll(
        inner, -2, 0)
    cols = np.arange(w)[None, :]
    far_l = inner & (cols < w // 2 - 2)
    far_r = inner & (cols >= w // 2 + 2)
    assert far_l.sum() > 20 and far_r.sum() > 20
    assert np.median(ratio[far_l]) / np.median(ratio[far_r]) == pytest.approx(1.3, rel=0.03)
    # the aims go down where the light is too much, by that factor, and stay within [0, 1]
    aim = 0.5 * np.array(des.target_intensity, float)  # well below 1: none held there
    lit = des.active & (des.designed_intensity > 0)
    new, m = R.screen_aims(aim, sl, np.asarray(des.alpha, float), lit)
    q = new / np.where(aim > 0, aim, np.nan)
    assert np.median(q[far_r]) / np.median(q[far_l]) == pytest.approx(1.3, rel=0.03)
    assert np.all((new[lit] > 0) & (new[lit] <= 1.0))
    # a traced view that is an affine image of the ideal one needs no correction
    red, cyan = _views(des, ext, shape, sun)
    sl = R.screen_light(0.5 * red + 0.1, 0.5 * cyan + 0.1, des, ext, sun_diameter=sun)
    ok = des.active & (sl["ideal"] > 0.05 * sl["ideal"].max())
    np.testing.assert_allclose(sl["traced"][ok], sl["ideal"][ok], rtol=1e-6, atol=1e-9)
    assert sl["slope"]["red"] == pytest.approx(0.5) and sl["offset"]["cyan"] == pytest.approx(0.1)


def test_screen_light_photon_noise_matches_poisson_draws():
    des = _circle(24)
    sun = math.radians(0.533)
    ext, shape = _grid(des, bins_per_pixel=3)
    red, cyan = _views(des, ext, shape, sun)
    unit = 0.01  # a bin of the direct sun's value holds 100 photons
    rng = np.random.default_rng(7)
    draws = []
    for _ in range(40):
        vr, vc = (rng.poisson(np.maximum(v, 0.0) / unit) * unit for v in (red, cyan))
        draws.append(R.screen_light(vr, vc, des, ext, sun_diameter=sun, unit_red=unit,
                                    unit_cyan=unit))
    lit = des.active & (draws[0]["ideal"] > 0.2 * draws[0]["ideal"].max())
    spread = np.std([d["traced"] for d in draws], axis=0)[lit]
    predicted = np.mean([d["sigma"] for d in draws], axis=0)[lit]
    assert np.median(spread / predicted) == pytest.approx(1.0, abs=0.2)
    for name in ("red", "cyan"):
        c = np.array([d["correlation"][name] for d in draws])
        n = np.mean([d["correlation_noise"][name] for d in draws])
        # to first order at the noisy view: on the large side, never below
        assert 0.5 < np.std(c) / n < 1.05
