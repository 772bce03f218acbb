"""The package's colour tables against colour-science, which they are copied from."""

import sys

import numpy as np
import pytest

colour = pytest.importorskip("colour")

from anaglyph_caustics.simulation import colour as col  # noqa: E402
from anaglyph_caustics.simulation import spectra  # noqa: E402
from anaglyph_caustics.simulation.tables import colour_tables  # noqa: E402

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "scripts"))
import make_colour_tables  # noqa: E402


def test_shipped_tables_equal_colour_science():
    shipped = colour_tables()
    fresh = make_colour_tables.tables()
    assert set(shipped) == set(fresh)
    for k, v in fresh.items():
        if k == "colour_science_version":
            continue
        np.testing.assert_array_equal(shipped[k], v, err_msg=k)


def test_spectra_read_the_shipped_tables():
    wl = np.linspace(355e-9, 835e-9, 97)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    for j in range(3):
        ref = np.interp(wl * 1e9, cmfs.wavelengths, cmfs.values[:, j], left=0, right=0)
        np.testing.assert_allclose(spectra.cie_cmfs(wl)[:, j], ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(col.cmfs(wl)[:, j], ref, rtol=0, atol=1e-15)
    d65 = colour.SDS_ILLUMINANTS["D65"]
    np.testing.assert_allclose(
        spectra.solar_spectrum("d65", wl),
        np.interp(wl * 1e9, d65.wavelengths, d65.values, left=0, right=0),
    )


@pytest.mark.parametrize("adapt", [True, False])
def test_xyz_to_srgb_equals_colour_science(adapt):
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-0.05, 1.3, size=(7, 5, 3)) * np.array([0.95, 1.0, 1.09])
    white = np.array([1.02, 1.0, 0.81])  # roughly the colour of sunlight, Y = 1
    xy = white[:2] / white.sum()
    if adapt:
        ref = colour.XYZ_to_sRGB(xyz, illuminant=xy, chromatic_adaptation_transform="CAT02")
    else:
        ref = colour.XYZ_to_sRGB(xyz, chromatic_adaptation_transform=None)
    ref = np.clip(np.nan_to_num(ref, nan=0.0), 0.0, 1.0)
    np.testing.assert_allclose(col.xyz_to_srgb(xyz, white, adapt=adapt), ref, atol=1e-12)


def test_pictures_need_no_colour_science():
    import subprocess

    code = (
        "import sys, numpy as np\n"
        "from anaglyph_caustics.simulation import colour as col, spectra\n"
        "col.xyz_to_srgb(np.ones((2, 2, 3)), np.array([1.0, 1.0, 1.0]))\n"
        "spectra.cie_cmfs(np.array([550e-9])); spectra.solar_spectrum('astm-g173', [5e-7])\n"
        "print('colour' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
