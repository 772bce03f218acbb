"""Exact, JSON-ready round trip of a :class:`LensGeometry` (for ``lens.json``).

Everything is in metres. Arrays become (nested) lists; NaN becomes ``None``. Python's
``json`` writes floats with ``repr``, which reads back bit for bit, so
``geometry_from_dict(json.loads(json.dumps(geometry_to_dict(g))))`` equals ``g``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..geometry_types import SEGMENT_KIND_NAMES, LensGeometry, RowProfile

__all__ = ["geometry_to_dict", "geometry_from_dict", "FORMAT", "VERSION"]

FORMAT = "anaglyph-caustics lens geometry"
VERSION = 1

#: Report entries that are arrays, with their dtype.
_REPORT_ARRAYS = {"pixel_facet_x_range": np.float64, "pixel_disparity_error": np.float64}
_FACET_ARRAYS = {
    "row": np.int64,
    "segment": np.int64,
    "pixel_column": np.int64,
    "alpha": np.float64,
    "landing_x": np.float64,
    "disparity": np.float64,
    "z_centre": np.float64,
}


def _float_list(a):
    """Nested list of floats with NaN as None."""
    a = np.asarray(a, dtype=np.float64)
    obj = a.astype(object)
    obj[np.isnan(a)] = None
    return obj.tolist()


def _from_float_list(v, dtype=np.float64):
    a = np.array(v, dtype=object)
    a[np.equal(a, None)] = np.nan
    return a.astype(dtype)


def _plain(v):
    """JSON-ready copy of a report value (dicts, lists, numbers)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _float_list(v) if v.dtype.kind == "f" else v.tolist()
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return None if math.isnan(f) else f
    return v


def geometry_to_dict(geometry: LensGeometry) -> dict:
    """JSON-ready description of the geometry, lengths in metres.

    Parameters
    ----------
    geometry : LensGeometry

    Returns
    -------
    dict
        ``format``, ``version``, ``units``, ``segment_kinds`` (code → name), ``z_top_m``,
        ``lens_width_m``, ``lens_depth_m``, ``lens_thickness_m``, ``x_range_m``,
        ``parameters``, ``reports`` (arrays as lists, NaN as ``None``; ``facets`` gives per
        facet segment its row, segment index, pixel column, angle, landing x, disparity,
        centre height) and ``rows``: per row ``row``, ``y_min_m``, ``y_max_m``,
        ``vertices_m`` (N × [x, z]), ``segment_kind`` (N), ``segment_pixel`` (N).
    """
    if not isinstance(geometry, LensGeometry):
        raise InputError(f"geometry_to_dict needs a LensGeometry, got {type(geometry).__name__}")
    rep = geometry.reports
    return {
        "format": FORMAT,
        "version": VERSION,
        "units": "metres; vertices are (x, z), counter-clockwise, screen at z = 0",
        "segment_kinds": {str(k): v for k, v in SEGMENT_KIND_NAMES.items()},
        "z_top_m": float(geometry.z_top),
        "lens_width_m": _plain(rep.get("lens_width_m")),
        "lens_depth_m": _plain(rep.get("lens_depth_m")),
        "lens_thickness_m": _plain(rep.get("lens_thickness_m")),
        "x_range_m": _plain(rep.get("x_range_m")),
        "parameters": _plain(geometry.parameters),
        "reports": _plain(rep),
        "rows": [
            {
                "row": int(r.row),
                "y_min_m": float(r.y_min),
                "y_max_m": float(r.y_max),
                "vertices_m": np.asarray(r.vertices, np.float64).tolist(),
                "segment_kind": np.asarray(r.segment_kind).astype(int).tolist(),
                "segment_pixel": np.asarray(r.segment_pixel).astype(int).tolist(),
            }
            for r in geometry.rows
        ],
    }


def geometry_from_dict(d: dict) -> LensGeometry:
    """Inverse of :func:`geometry_to_dict` (exact).

    Raises
    ------
    InputError
        If ``d`` is not a geometry written by :func:`geometry_to_dict`.
    """
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise InputError("not a lens geometry dictionary (format field missing); pass geometry_to_dict's output")
    if d.get("version") != VERSION:
        raise InputError(f"lens geometry version {d.get('version')!r} is not supported; expected {VERSION}")
    rows = []
    for r in d["rows"]:
        v = np.array(r["vertices_m"], dtype=np.float64).reshape(-1, 2)
        rows.append(
            RowProfile(
                row=int(r["row"]),
                vertices=v,
                segment_kind=np.array(r["segment_kind"], dtype=np.int8),
                segment_pixel=np.array(r["segment_pixel"], dtype=np.int32),
                y_min=float(r["y_min_m"]),
                y_max=float(r["y_max_m"]),
            )
        )
    reports = dict(d["reports"])
    for key, dt in _REPORT_ARRAYS.items():
        if key in reports:
            reports[key] = _from_float_list(reports[key], dt)
    if "facets" in reports:
        reports["facets"] = {
            key: (_from_float_list(val, _FACET_ARRAYS[key]) if _FACET_ARRAYS.get(key) is np.float64
                  else np.array(val, dtype=_FACET_ARRAYS.get(key, np.int64)))
            for key, val in reports["facets"].items()
        }
    return LensGeometry(rows=tuple(rows), z_top=float(d["z_top_m"]),
                        parameters=dict(d["parameters"]), reports=reports)
