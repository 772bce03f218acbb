"""Sun, observer and filter spectra (simulation.spectra) against the reference figures."""

import numpy as np
import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.simulation import spectra as sp

NM = np.arange(380, 781) * 1e-9


def test_astm_g173_direct_circumsolar_irradiance():
    # physical-data.md: ≈ 900 W/m² in total, ≈ 468 W/m² in 380-780 nm
    assert sp.solar_irradiance((380e-9, 780e-9)) == pytest.approx(468.0, rel=0.005)
    assert sp.solar_irradiance((280e-9, 4000e-9)) == pytest.approx(900.0, rel=0.01)
    e = sp.solar_spectrum("astm-g173", NM)
    assert np.all(e > 0) and 1.0 < e.max() < 2.0  # W m⁻² nm⁻¹
    with pytest.raises(InputError, match="empty"):
        sp.solar_irradiance((700e-9, 400e-9))


def test_d65_and_flat():
    d = sp.solar_spectrum("d65", np.array([560e-9]))
    assert d[0] == pytest.approx(100.0, rel=0.01)  # D65 is normalised to 100 at 560 nm
    np.testing.assert_array_equal(sp.solar_spectrum("flat", NM), 1.0)
    with pytest.raises(InputError, match="spectrum"):
        sp.solar_spectrum("moon", NM)
    with pytest.raises(InputError, match="nanometres"):
        sp.solar_spectrum("flat", [550.0])


def test_cie_cmfs():
    c = sp.cie_cmfs(NM)
    assert c.shape == (NM.size, 3)
    assert NM[np.argmax(c[:, 1])] == pytest.approx(555e-9)
    assert c[175, 1] == pytest.approx(1.0, abs=1e-3)  # 555 nm
    # equal-energy white: ∫x̄ = ∫ȳ = ∫z̄ for the CIE 1931 observer (to ≈ 0.1 %)
    s = sp.cie_cmfs(np.arange(360, 831) * 1e-9).sum(axis=0)
    np.testing.assert_allclose(s / s[1], 1.0, rtol=2e-3)
    assert np.all(sp.cie_cmfs(np.array([300e-9, 900e-9])) == 0)


def test_default_filters_follow_the_wratten_figures():
    red = sp.filter_red(np.array([570, 590, 600, 610, 620, 650, 700]) * 1e-9)
    np.testing.assert_allclose(red, [0, 0.13, 0.50, 0.75, 0.83, 0.87, 0.90], atol=1e-12)
    assert np.all(np.diff(sp.filter_red(NM)) >= 0)
    cyan = sp.filter_cyan(NM)
    assert NM[np.argmax(cyan)] == pytest.approx(480e-9)
    assert cyan.max() == pytest.approx(0.53)
    half = NM[cyan >= 0.265]
    assert half[0] == pytest.approx(440e-9, abs=1e-9)
    assert half[-1] == pytest.approx(530e-9, abs=1e-9)
    assert np.all(cyan[NM >= 570e-9] < 0.01)


def test_filter_centroids_under_sunlight_are_near_c_and_f_lines():
    # physical-data.md: radiometric centroids ≈ 649 nm (red) and ≈ 486 nm (cyan)
    w = np.arange(380, 701) * 1e-9
    e = sp.solar_spectrum("astm-g173", w)
    for f, expect in ((sp.filter_red, 649e-9), (sp.filter_cyan, 486e-9)):
        t = f(w)
        assert np.sum(w * e * t) / np.sum(e * t) == pytest.approx(expect, abs=4e-9)


def test_filter_curve_validation_and_csv(tmp_path):
    with pytest.raises(InputError, match="increase"):
        sp.FilterCurve((600e-9, 500e-9), (0.1, 0.2))
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        sp.FilterCurve((500e-9, 600e-9), (0.1, 1.2))
    with pytest.raises(InputError, match="two"):
        sp.FilterCurve((500e-9,), (0.1,))
    f = tmp_path / "red.csv"
    f.write_text("wavelength_nm,transmittance\n500,0\n600,50\n700,90\n")
    c = sp.FilterCurve.from_csv(f)
    assert c.name == "red"
    np.testing.assert_allclose(c(np.array([550e-9, 650e-9, 800e-9])), [0.25, 0.7, 0.9])
    d = c.to_dict()
    assert sp.FilterCurve(tuple(d["wavelengths_m"]), tuple(d["transmittance"]), d["name"]) == c
    with pytest.raises(InputError, match="cannot read"):
        sp.FilterCurve.from_csv(tmp_path / "missing.csv")


def test_bandpass_filter_has_its_stated_width_and_edges():
    f = sp.bandpass_filter(656.3e-9, 10e-9)
    c, w = 656.3e-9, 10e-9
    np.testing.assert_allclose(f(np.array([c, c - w / 2, c + w / 2])), [0.9, 0.45, 0.45],
                               rtol=1e-3)
    # three cavities: 1 % of the peak at ±99^(1/6) FWHM/2 = ±10.8 nm, nothing at ±30 nm
    assert f(c + 99 ** (1 / 6) * w / 2) == pytest.approx(0.009, rel=0.05)
    assert f(np.array([c - 30e-9, c + 30e-9, 400e-9])).max() < 1e-4
    with pytest.raises(InputError, match="band-pass"):
        sp.bandpass_filter(656.3e-9, -1e-9)


def test_narrowband_glasses_put_the_design_wavelengths_on_their_centres():
    """The mean index behind a narrow, symmetric band is that of its centre, to the
    curvature of n(λ) over ±5 nm and the sun's slope: within 0.3 nm of the C and F lines."""
    red, cyan = sp.FILTER_SETS["narrowband"]
    g = sp.glasses_from_filters("pmma", red, cyan)
    assert g.wavelength_red == pytest.approx(656.3e-9, abs=0.3e-9)
    assert g.wavelength_cyan == pytest.approx(486.1e-9, abs=0.3e-9)
    assert sp.FILTER_SETS["wratten"] == (sp.DEFAULT_FILTER_RED, sp.DEFAULT_FILTER_CYAN)


def test_cli_filters_choice_and_csv_override(tmp_path):
    from anaglyph_caustics import cli

    parser = cli.build_parser()
    args = parser.parse_args(["simulate", str(tmp_path), "--filters", "narrowband"])
    assert cli._filter_curves(args) == sp.FILTER_SETS["narrowband"]
    csv = tmp_path / "red.csv"
    csv.write_text("wavelength_nm,transmittance\n600,0\n650,80\n700,80\n")
    args = parser.parse_args(["simulate", str(tmp_path), "--filters", "narrowband",
                              "--filter-red-csv", str(csv)])
    red, cyan = cli._filter_curves(args)
    assert red.name == "red" and red(650e-9) == pytest.approx(0.8)
    assert cyan == sp.FILTER_SETS["narrowband"][1]
    args = parser.parse_args(["simulate", str(tmp_path)])
    assert cli._filter_curves(args) == (None, None)  # the defaults, recorded as such
