"""File exchange at the edge of the pipeline: lens.json, previews and fabrication files.

Fabrication files (all in millimetres, see ``docs/fabrication-files.md``):

* ``rows.svg`` and ``rows.dxf`` -- every lens row as a closed cut outline laid out on
  sheets for a laser cutter (:mod:`.svg`, :mod:`.dxf`, :mod:`.layout`);
* ``lens.stl``, ``lens.3mf`` (written by default), ``lens.ply``, ``lens.obj`` (on
  request) -- the whole lens as one watertight solid (:mod:`.mesh`, :mod:`.mesh_io`).

:class:`FabricationParameters` and :func:`write_fabrication_files` are imported lazily so
that ``import anaglyph_caustics.exchange.lens_json`` does not pay for trimesh and ezdxf.
"""

from __future__ import annotations

__all__ = ["FabricationParameters", "write_fabrication_files", "DEFAULT_FORMATS", "FORMATS"]


def __getattr__(name):
    if name in __all__:
        from . import fabrication

        return getattr(fabrication, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
