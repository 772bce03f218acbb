"""The colour tables the simulation ships as package data.

``data/colour_tables.npz`` holds copies of colour-science's tables, written by
``scripts/make_colour_tables.py`` and checked against colour-science by the tests:

``cmfs_nm``, ``cmfs``
    CIE 1931 2° colour matching functions x̄, ȳ, z̄, (471,) nm and (471, 3), 360-830 nm.
``astm_g173_nm``, ``astm_g173``
    ASTM G173-03 direct + circumsolar spectrum, nm and W m⁻² nm⁻¹.
``d65_nm``, ``d65``
    CIE illuminant D65, nm and relative power (100 at 560 nm).
``srgb_xyz_to_rgb``, ``srgb_white_xy``
    (3, 3) matrix from CIE XYZ to linear sRGB (IEC 61966-2-1) and sRGB's white, CIE xy.
``cat02``
    (3, 3) CAT02 matrix from XYZ to the sharpened cone space of the von Kries adaptation.

Reading the file takes about a millisecond, where importing colour-science takes seconds.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np

__all__ = ["colour_tables"]

_FILE = "colour_tables.npz"


@lru_cache(maxsize=1)
def colour_tables() -> dict:
    """All tables of ``data/colour_tables.npz``, by name (see the module notes), cached.

    Returns
    -------
    dict of str to ndarray
        Read-only arrays.
    """
    ref = resources.files(__package__).joinpath("data", _FILE)
    with ref.open("rb") as f, np.load(f, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    for v in out.values():
        v.setflags(write=False)
    return out
