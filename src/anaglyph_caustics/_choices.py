"""The names a user picks from, in one place for the command line and the checks.

Plain tuples of strings with no imports, so that the command line's ``--help`` can list
them without loading the numerical modules.
"""

from __future__ import annotations

from .errors import InputError

__all__ = ["CUE_KINDS", "DEFAULT_FORMATS", "FORMATS", "check_cue_kind"]

#: What the second input image holds: a disparity map, a depth map or a parallax map.
CUE_KINDS = ("disparity", "depth", "parallax")

#: Fabrication file formats :func:`~anaglyph_caustics.exchange.write_fabrication_files`
#: can write.
FORMATS = ("svg", "dxf", "stl", "3mf", "ply", "obj")

#: The formats written unless others are asked for: the cut outlines for a laser or a
#: mill's CAM (SVG, DXF) and the solid for a slicer (STL, 3MF). PLY and OBJ hold the
#: same solid for renderers and CAD; they are written on request (``--formats all``,
#: ``anaglyph-caustics export``, :meth:`~anaglyph_caustics.Lens.export`).
DEFAULT_FORMATS = ("svg", "dxf", "stl", "3mf")


def check_cue_kind(cue_kind: str) -> str:
    """Return ``cue_kind`` if it is one of :data:`CUE_KINDS`, else raise ``InputError``.

    Examples
    --------
    >>> check_cue_kind("depth")
    'depth'
    >>> check_cue_kind("height")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    anaglyph_caustics.errors.InputError: cue kind 'height' is unknown; use disparity, depth or ...
    """
    if cue_kind not in CUE_KINDS:
        names = ", ".join(CUE_KINDS[:-1]) + " or " + CUE_KINDS[-1]
        raise InputError(f"cue kind {cue_kind!r} is unknown; use {names}")
    return cue_kind
