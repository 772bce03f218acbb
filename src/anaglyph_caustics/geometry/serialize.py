"""Exact, JSON-ready round trip of a :class:`LensGeometry` (for ``lens.json``).

Everything is in metres. Arrays become flat lists (columns); NaN becomes ``None``; or,
with ``arrays=True``, they stay numpy arrays for the binary sidecar of ``lens.json``
(:mod:`anaglyph_caustics.exchange.lens_json`). The readers take either. Python's
``json`` writes floats with ``repr``, which reads back bit for bit, so
``geometry_from_dict(json.loads(json.dumps(geometry_to_dict(g))))`` equals ``g``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..geometry_types import SEGMENT_KIND_NAMES, LensGeometry, RowProfile

__all__ = [
    "geometry_to_dict",
    "geometry_from_dict",
    "rows_to_list",
    "rows_from_list",
    "FORMAT",
    "VERSION",
]

FORMAT = "anaglyph-caustics lens geometry"
VERSION = 1

#: Report entries that are per-pixel arrays (H, W) or (H, W, 2): stored as flat columns.
_PIXEL_ARRAYS = {
    "pixel_facet_x_range": ("x_min_m", "x_max_m"),
    "pixel_subdivision_error": ("values",),
    "pixel_disparity_error": ("values",),
}
_FACET_DTYPES = {
    "row": np.int64,
    "segment": np.int64,
    "pixel_column": np.int64,
    "landing_x": np.float64,
    "disparity": np.float64,
}


def _float_column(a):
    """Flat list of floats with NaN as None (fast: one tolist, then the NaN holes)."""
    a = np.ascontiguousarray(a, dtype=np.float64).ravel()
    out = a.tolist()
    for i in np.flatnonzero(np.isnan(a)).tolist():
        out[i] = None
    return out


def _from_float_column(v, shape=None):
    a = np.array(v, dtype=np.float64)  # None -> NaN
    return a if shape is None else a.reshape(shape)


def _plain(v, arrays=False):
    """JSON-ready copy of a report value (dicts, lists, numbers); arrays kept if asked."""
    if isinstance(v, dict):
        return {str(k): _plain(x, arrays) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x, arrays) for x in v]
    if isinstance(v, np.ndarray):
        if arrays:
            return np.ascontiguousarray(v).ravel()
        return _float_column(v) if v.dtype.kind == "f" else v.ravel().tolist()
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return None if math.isnan(f) else f
    return v


def _reports_to_dict(rep, arrays=False):
    column = (lambda a: np.ascontiguousarray(a, np.float64).ravel()) if arrays else _float_column
    out = {}
    for key, val in rep.items():
        if key in _PIXEL_ARRAYS:
            a = np.asarray(val, np.float64)
            cols = _PIXEL_ARRAYS[key]
            entry = {"shape": [int(a.shape[0]), int(a.shape[1])]}
            if len(cols) == 1:
                entry[cols[0]] = column(a)
            else:
                for j, c in enumerate(cols):
                    entry[c] = column(a[..., j])
            out[key] = entry
        else:
            out[key] = _plain(val, arrays)
    return out


def rows_to_list(rows, *, arrays: bool = False) -> list:
    """Return the row outlines as JSON-ready dicts, one per row (a geometry's ``rows``).

    Parameters
    ----------
    rows : sequence of RowProfile
    arrays : bool
        Keep the per-vertex columns as numpy arrays (float64 ``x_m``, ``z_m``; int8
        ``segment_kind``; int32 ``segment_pixel``) instead of lists, for a writer that
        stores arrays in a binary sidecar (``exchange.lens_json``).

    Returns
    -------
    list of dict
        Per row ``row``, ``y_min_m``, ``y_max_m``, ``x_m``, ``z_m``, ``segment_kind``,
        ``segment_pixel``.
    """
    out = []
    for r in rows:
        v = np.asarray(r.vertices, np.float64)
        kind = np.asarray(r.segment_kind).astype(np.int8)
        pixel = np.asarray(r.segment_pixel).astype(np.int32)
        cols = (np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]), kind, pixel)
        if not arrays:
            cols = tuple(c.tolist() for c in cols)
        out.append(
            {
                "row": int(r.row),
                "y_min_m": float(r.y_min),
                "y_max_m": float(r.y_max),
                "x_m": cols[0],
                "z_m": cols[1],
                "segment_kind": cols[2],
                "segment_pixel": cols[3],
            }
        )
    return out


def rows_from_list(rows) -> tuple:
    """Inverse of :func:`rows_to_list` (lists or arrays): a tuple of :class:`RowProfile`."""
    out = []
    for r in rows:
        v = np.column_stack([np.asarray(r["x_m"], dtype=np.float64),
                             np.asarray(r["z_m"], dtype=np.float64)])
        out.append(
            RowProfile(
                row=int(r["row"]),
                vertices=v,
                segment_kind=np.asarray(r["segment_kind"], dtype=np.int8),
                segment_pixel=np.asarray(r["segment_pixel"], dtype=np.int32),
                y_min=float(r["y_min_m"]),
                y_max=float(r["y_max_m"]),
            )
        )
    return tuple(out)


def _reports_from_dict(d):
    rep = {}
    for key, val in d.items():
        if key in _PIXEL_ARRAYS:
            shape = tuple(val["shape"])
            cols = [_from_float_column(val[c], shape) for c in _PIXEL_ARRAYS[key]]
            rep[key] = cols[0] if len(cols) == 1 else np.stack(cols, axis=-1)
        elif key == "facets":
            rep[key] = {k: (_from_float_column(v) if _FACET_DTYPES.get(k, np.float64) is np.float64
                            else np.array(v, dtype=_FACET_DTYPES[k]).reshape(-1))
                        for k, v in val.items()}
        else:
            rep[key] = val
    return rep


def geometry_to_dict(geometry: LensGeometry, *, arrays: bool = False) -> dict:
    """JSON-ready description of the geometry, lengths in metres.

    Parameters
    ----------
    geometry : LensGeometry
    arrays : bool
        Keep every array (row columns, per-pixel and per-facet reports) as a flat numpy
        array, NaN as NaN, instead of a list: for ``exchange.lens_json``, which stores
        arrays in the binary sidecar ``lens.npz`` (default: lists, NaN as ``None``).

    Returns
    -------
    dict
        ``format``, ``version``, ``units``, ``segment_kinds`` (code → name), ``z_top_m``,
        ``lens_width_m``, ``lens_depth_m``, ``lens_thickness_m``, ``x_range_m``,
        ``parameters``, ``reports`` (arrays as flat lists, NaN as ``None``; per-pixel
        arrays as ``{"shape": [H, W], columns...}`` in row-major order, e.g.
        ``pixel_facet_x_range`` with ``x_min_m`` and ``x_max_m``; ``facets`` gives per
        facet segment its row, segment index, pixel column, landing x, disparity) and
        ``rows``: per row ``row``, ``y_min_m``, ``y_max_m``, the
        vertices as two flat columns ``x_m`` and ``z_m`` (N), ``segment_kind`` (N) and
        ``segment_pixel`` (N); segment ``i`` runs from vertex ``i`` to ``(i + 1) % N``.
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
        "reports": _reports_to_dict(rep, arrays),
        "rows": rows_to_list(geometry.rows, arrays=arrays),
    }


def geometry_from_dict(d: dict) -> LensGeometry:
    """Inverse of :func:`geometry_to_dict` (exact).

    Raises
    ------
    InputError
        If ``d`` is not a geometry written by :func:`geometry_to_dict`.
    """
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise InputError(
            "not a lens geometry dictionary (format field missing); "
            "pass geometry_to_dict's output"
        )
    if d.get("version") != VERSION:
        raise InputError(
            f"lens geometry version {d.get('version')!r} is not supported; expected {VERSION}"
        )
    try:
        return _geometry_from_dict(d)
    except KeyError as exc:
        raise InputError(f"lens geometry lacks the key {exc}; design the lens again") from exc
    except (TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
        raise InputError(
            f"lens geometry is broken ({type(exc).__name__}: {exc}); design the lens again"
        ) from exc


def _geometry_from_dict(d: dict) -> LensGeometry:
    rows = rows_from_list(d["rows"])
    reports = _reports_from_dict(d["reports"])
    return LensGeometry(rows=rows, z_top=float(d["z_top_m"]),
                        parameters=dict(d["parameters"]), reports=reports)
