"""Lens geometry: the designed prisms as row outlines (paper §3 Figs. 5-6, §4 Fig. 10).

Public interface (see ``docs/modules.md``):

* :class:`GeometryParameters` — profile, alignment, fill and fabrication limits;
* :func:`build_geometry` — ``LensDesign`` → :class:`~anaglyph_caustics.geometry_types.LensGeometry`;
* :func:`as_fabricated` — the outline a fabrication process's tool really leaves;
* :func:`geometry_to_dict` / :func:`geometry_from_dict` — exact, JSON-ready round trip.
"""

from .build import build_geometry
from .fabricated import as_fabricated
from .parameters import ALIGNMENTS, PROFILES, GeometryParameters
from .serialize import geometry_from_dict, geometry_to_dict

__all__ = [
    "GeometryParameters",
    "PROFILES",
    "ALIGNMENTS",
    "build_geometry",
    "as_fabricated",
    "geometry_to_dict",
    "geometry_from_dict",
]
