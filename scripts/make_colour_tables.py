"""Write the colour tables the simulation ships as package data, from colour-science.

The simulation needs a few tables of colour science at run time: the CIE 1931 2° colour
matching functions, the ASTM G173-03 direct + circumsolar solar spectrum, CIE illuminant
D65, and the sRGB and CAT02 matrices. Importing colour-science costs seconds, so they are
copied once into ``src/anaglyph_caustics/simulation/data/colour_tables.npz`` by this
script; ``tests/test_colour_tables.py`` checks the file against colour-science.

Run (needs the ``test`` extra, which brings colour-science)::

    python scripts/make_colour_tables.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUT = (
    Path(__file__).resolve().parents[1]
    / "src"
    / "anaglyph_caustics"
    / "simulation"
    / "data"
    / "colour_tables.npz"
)


def tables() -> dict:
    """Return the tables, as arrays keyed by their names in the ``.npz`` (module notes)."""
    import colour
    from colour.plotting.datasets.astm_g_173 import SD_ASTMG173_DIRECT_CIRCUMSOLAR as sun

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    d65 = colour.SDS_ILLUMINANTS["D65"]
    srgb = colour.RGB_COLOURSPACES["sRGB"]
    return {
        "cmfs_nm": np.asarray(cmfs.wavelengths, dtype=float),
        "cmfs": np.asarray(cmfs.values, dtype=float),
        "astm_g173_nm": np.asarray(sun.wavelengths, dtype=float),
        "astm_g173": np.asarray(sun.values, dtype=float),
        "d65_nm": np.asarray(d65.wavelengths, dtype=float),
        "d65": np.asarray(d65.values, dtype=float),
        "srgb_xyz_to_rgb": np.asarray(srgb.matrix_XYZ_to_RGB, dtype=float),
        "srgb_white_xy": np.asarray(srgb.whitepoint, dtype=float),
        "cat02": np.asarray(colour.adaptation.CAT_CAT02, dtype=float),
        "colour_science_version": np.asarray(colour.__version__),
    }


def main() -> None:
    """Write :data:`OUT`."""
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, **tables())
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
