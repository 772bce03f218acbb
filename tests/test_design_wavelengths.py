"""Design wavelengths from the filters (simulation.spectra.glasses_from_filters)."""

import json

import numpy as np
import pytest

from anaglyph_caustics import cli
from anaglyph_caustics.design import design
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.geometry import GeometryParameters, build_geometry
from anaglyph_caustics.materials import Glasses, Material, get_material
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.simulation import SimulationParameters, run
from anaglyph_caustics.simulation import spectra as sp
from anaglyph_caustics.simulation.tracer import TraceLens, trace


def _linear_material():
    """A tabulated material with n(λ) = 1.6 - 0.2 (λ / µm): the mean index is closed-form."""
    wl = np.linspace(380e-9, 800e-9, 421)
    return Material("linear", "test", (380e-9, 800e-9), table_wavelength=tuple(wl),
                    table_index=tuple(1.6 - 0.2 * wl * 1e6))


def test_box_filter_on_flat_light_gives_the_box_centre_for_a_linear_index():
    box = sp.FilterCurve.from_points_nm([(380, 0), (499, 0), (500, 1), (560, 1), (561, 0),
                                         (800, 0)])
    lam, n_bar = sp.transmitted_index(_linear_material(), box, spectrum="flat",
                                      wavelength_range=(400e-9, 700e-9))
    assert lam == pytest.approx(530e-9, abs=1e-12)
    assert n_bar == pytest.approx(1.6 - 0.2 * 0.530, abs=1e-12)


def test_mean_index_is_not_the_wavelength_centroid_for_a_convex_index():
    # PMMA's n(λ) is convex, so the red filter's mean index sits at a shorter wavelength
    # than its radiometric centroid (≈ 649 nm on 400-700 nm)
    mat = get_material("pmma")
    wl = np.arange(400, 701) * 1e-9
    w = sp.solar_spectrum("astm-g173", wl) * sp.filter_red(wl)
    centroid = float(np.sum(w * wl) / np.sum(w))
    lam, n_bar = sp.transmitted_index(mat, sp.DEFAULT_FILTER_RED)
    n = mat.refractive_index(wl, check=False)
    assert n_bar == pytest.approx(float(np.sum(w * n) / np.sum(w)), rel=1e-12)
    assert mat.refractive_index(lam) == pytest.approx(n_bar, abs=1e-10)
    assert lam < centroid - 1e-9


def test_glasses_from_filters_and_a_csv_curve(tmp_path):
    g = sp.glasses_from_filters("pmma")
    assert 470e-9 < g.wavelength_cyan < 495e-9 and 630e-9 < g.wavelength_red < 660e-9
    assert g.source.startswith("filters:") and "Wratten #25" in g.source
    # a measured curve as CSV, in percent, with a header line: same result as the table
    csv = tmp_path / "red.csv"
    rows = "\n".join(f"{nm},{100 * t}" for nm, t in sp.WRATTEN_25_POINTS)
    csv.write_text("wavelength_nm,transmittance_percent\n" + rows + "\n")
    g2 = sp.glasses_from_filters("pmma", sp.FilterCurve.from_csv(csv))
    assert g2.wavelength_red == pytest.approx(g.wavelength_red, rel=1e-12)
    assert "red" in g2.source  # the CSV's name
    # the provenance survives lens.json's parameter dictionary
    p = DesignParameters(glasses=g)
    assert DesignParameters.from_dict(p.to_dict()).glasses == g
    assert Glasses().source == "fixed"


def test_a_filter_that_passes_nothing_is_refused():
    uv = sp.FilterCurve.from_points_nm([(300, 1), (350, 1), (360, 0), (830, 0)], "uv")
    with pytest.raises(InputError, match="passes none"):
        sp.glasses_from_filters("pmma", filter_cyan=uv)


def test_cli_design_wavelengths_filters(tmp_path):
    out = tmp_path / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "12", "-o", str(out),
                     "--design-wavelengths", "filters", "--quiet"]) == 0
    g = json.loads((out / "lens.json").read_text())["parameters"]["glasses"]
    ref = sp.glasses_from_filters("pmma")
    assert g["wavelength_red_m"] == pytest.approx(ref.wavelength_red, rel=1e-12)
    assert g["source"] == ref.source
    assert cli.main(["design", "--example", "circle", "--width", "12", "-o", str(out),
                     "--force", "--design-wavelengths", "filters", "--lambda-red-nm", "650",
                     "--quiet"]) == 2


def _traced_slope(glasses):
    inten, cue, info = load_example("circle")
    p = DesignParameters(setup=Setup(0.2, 0.2 / inten.shape[1]), glasses=glasses)
    des = design(inten, cue, p, cue_kind=info["cue_kind"])
    geom = build_geometry(des, GeometryParameters())
    r = trace(TraceLens.from_design(des, geom),
              SimulationParameters(photons=3_000_000, seed=3, screen_distances=(0.2,)))
    return run.analyse(r, des, geom)[2]["disparity_measured_vs_designed_slope"]


@pytest.mark.slow
def test_filter_design_wavelengths_make_the_measured_disparity_scale_one():
    # the F and C lines predict a disparity ≈ 2 % too small; the filters' mean-index
    # wavelengths bring the measured-over-designed scale within 1 % of 1
    fixed = _traced_slope(Glasses())
    filt = _traced_slope(sp.glasses_from_filters("pmma"))
    assert abs(fixed - 1.0) > 0.01
    assert abs(filt - 1.0) < 0.01
