"""Materials and glasses against the reference data (shared/reference/physical-data.md)."""

import math

import numpy as np
import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.materials import (
    MATERIALS,
    ZIGZAG_MIN_INDEX,
    Glasses,
    Material,
    get_material,
    material_from_refractiveindex,
    sellmeier_index,
)

# Check values of physical-data.md (5 decimals)
WAVELENGTHS_NM = [450, 486.13, 532, 587.56, 610, 632.8, 656.27]
CHECK = {
    "pmma": [1.49975, 1.49654, 1.49341, 1.49060, 1.48968, 1.48884, 1.48808],
    "pmma-sultanova": [1.50061, 1.49711, 1.49369, 1.49062, 1.48962, 1.48871, 1.48788],
    "polycarbonate": [1.60778, 1.59960, 1.59174, 1.58476, 1.58251, 1.58047, 1.57861],
    "n-bk7": [1.52532, 1.52238, 1.51947, 1.51680, 1.51591, 1.51509, 1.51432],
}


@pytest.mark.parametrize("name", sorted(CHECK))
def test_sellmeier_check_values(name):
    n = MATERIALS[name].refractive_index(np.array(WAVELENGTHS_NM) * 1e-9)
    np.testing.assert_allclose(n, CHECK[name], rtol=0, atol=0.5e-5)


def test_sellmeier_formula_by_hand():
    # n^2 = 1 + B λ²/(λ² - C) with λ in µm: one term, by hand
    lam = 0.5
    n2 = 1 + 1.1819 * lam**2 / (lam**2 - 0.011313)
    assert sellmeier_index(0.5e-6, [1.1819], [0.011313]) == pytest.approx(math.sqrt(n2), rel=1e-15)


def test_wavelength_outside_the_formula_is_refused():
    with pytest.raises(
        InputError,
        match=r"380\.0 nm is outside the range of pmma's dispersion formula \(404\.7-1083\.0 nm\)",
    ):
        MATERIALS["pmma"].refractive_index(380e-9)
    with pytest.raises(InputError, match="red design wavelength 1200.0 nm is outside"):
        Glasses(486.1e-9, 1200e-9).indices(MATERIALS["pmma"])
    with pytest.raises(InputError, match="cyan design wavelength 420.0 nm"):
        Glasses(420e-9, 656.3e-9).indices(MATERIALS["pmma-sultanova"])


def test_low_index_material_is_refused():
    # n ≈ sqrt(1 + 0.9) ≈ 1.38 < 1/sin 45° ≈ 1.414
    low = Material("low", "test", (0.4e-6, 1.0e-6), (0.9,), (0.01,))
    assert low.refractive_index(656.3e-9) < ZIGZAG_MIN_INDEX
    with pytest.raises(
        InputError, match=r"not above 1/sin45°=1\.4142: the 45° zigzag fill cannot block light"
    ):
        Glasses().indices(low)
    assert ZIGZAG_MIN_INDEX == pytest.approx(math.sqrt(2), rel=1e-15)


def test_material_without_normal_dispersion_is_refused():
    flat = Material(
        "flat", "test", (0.4e-6, 0.8e-6), table_wavelength=(0.4e-6, 0.8e-6), table_index=(1.5, 1.5)
    )
    with pytest.raises(InputError, match="no normal dispersion"):
        Glasses().indices(flat)


def test_bad_material_definitions_are_refused():
    with pytest.raises(InputError, match="neither Sellmeier coefficients nor a table"):
        Material("x", "test", (0.4e-6, 1e-6))
    with pytest.raises(InputError, match="2 B but 1 C"):
        Material("x", "test", (0.4e-6, 1e-6), (1.0, 0.1), (0.01,))
    with pytest.raises(InputError, match="not an interval"):
        Material("x", "test", (1e-6, 0.4e-6), (1.0,), (0.01,))
    with pytest.raises(InputError, match="unknown material 'unobtainium'"):
        get_material("unobtainium")


def test_glasses():
    g = Glasses()
    assert (g.wavelength_cyan, g.wavelength_red) == (486.1e-9, 656.3e-9)
    assert g.wavelength_mean == pytest.approx(571.2e-9)
    with pytest.raises(InputError, match="cyan must be shorter than red"):
        Glasses(656.3e-9, 486.1e-9)
    n_c, n_r, n_m = g.indices(MATERIALS["pmma"])
    assert n_c > n_m > n_r


@pytest.mark.parametrize("name", sorted(MATERIALS))
def test_material_dict_round_trip(name):
    m = MATERIALS[name]
    assert Material.from_dict(m.to_dict()) == m


def test_refractiveindex_database_matches_the_preset():
    m = material_from_refractiveindex("organic", "poly_methyl_methacrylate", "Szczurowski")
    assert m.kind == "table"
    lam = np.linspace(420e-9, 840e-9, 43)
    np.testing.assert_allclose(
        m.refractive_index(lam), MATERIALS["pmma"].refractive_index(lam), rtol=0, atol=1e-5
    )
    assert get_material("organic/poly_methyl_methacrylate/Szczurowski").name == m.name
    with pytest.raises(InputError, match="not found or unreadable"):
        material_from_refractiveindex("organic", "no_such_book", "nobody")
