"""``lens.json``: everything an outside renderer needs to place the lens and check it.

The schema is documented key by key in ``docs/lens-json.md``. SI units throughout
(metres, radians). The output is deterministic: the same design gives the same bytes
(keys in a fixed order, floats written with Python's shortest round-trip ``repr``, NaN
as ``null``), and reading it back with :func:`design_from_dict` gives the design's arrays
bit for bit.

The relaxation history goes to a separate file (:func:`write_history`): JSON (for a
``.json`` path) or CSV (for a ``.csv`` path), one entry per iteration.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from .._atomic import atomic_file
from ..design_types import LensDesign, RelaxationHistory
from ..errors import InputError
from ..parameters import DesignParameters

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "PIXEL_COLUMNS",
    "lens_dict",
    "dumps",
    "write_lens_json",
    "read_lens_json",
    "as_fabricated_from_dict",
    "read_as_fabricated",
    "design_from_dict",
    "history_dict",
    "write_history",
]

FORMAT_NAME = "anaglyph-caustics lens"
FORMAT_VERSION = 1

#: Per-pixel columns of ``"pixels"``: name → (LensDesign attribute or None, unit).
PIXEL_COLUMNS = {
    "row": (None, "index"),
    "col": (None, "index"),
    "x": (None, "m"),
    "y": (None, "m"),
    "active": ("active", "bool"),
    "target_intensity": ("target_intensity", "1"),
    "designed_intensity": ("designed_intensity", "1"),
    "target_disparity": ("target_disparity", "m"),
    "designed_disparity": ("designed_disparity", "m"),
    "target_parallax": ("target_parallax", "m/m"),
    "designed_parallax": ("designed_parallax", "m/m"),
    "alpha": ("alpha", "rad"),
    "prism_x": ("prism_x", "m"),
    "prism_width": ("prism_width", "m"),
    "facet_centre_z": (None, "m"),
    "intensity_error": ("intensity_error", "1"),
    "disparity_error": ("disparity_error", "1"),
    "initial_alpha": ("initial_alpha", "rad"),
    "initial_prism_x": ("initial_prism_x", "m"),
    "initial_prism_width": ("initial_prism_width", "m"),
}


# --------------------------------------------------------------------------- encoding


def _scalar(v):
    """JSON text of one scalar (NaN and infinities as null)."""
    if v is None:
        return "null"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return repr(f) if math.isfinite(f) else "null"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    raise TypeError(f"cannot write {type(v).__name__} to lens.json")


def _is_scalar(v):
    return v is None or isinstance(v, (bool, int, float, str, np.generic))


def _json_default(v):
    """Numpy scalars for the C encoder."""
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    raise TypeError(f"cannot write {type(v).__name__} to lens.json")


_COMPACT = json.JSONEncoder(
    ensure_ascii=False, separators=(",", ":"), allow_nan=True, default=_json_default
)


def _compact(obj):
    """One-line JSON of a list by the C encoder (floats by ``repr``), or None.

    Non-finite floats must become ``null``. Where the text has no string at all (no
    ``"``), the encoder's ``NaN``, ``Infinity`` and ``-Infinity`` tokens can only be
    numbers and are replaced; otherwise None is returned and the caller writes the list
    element by element.
    """
    text = _COMPACT.encode(obj)
    if "NaN" in text or "Infinity" in text:
        if '"' in text:
            return None
        text = text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
    return text


def _encode(obj, indent, level, out):
    pad = " " * (indent * (level + 1))
    end = " " * (indent * level)
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, dict):
        if not obj:
            out.append("{}")
            return
        out.append("{\n")
        for k, (key, val) in enumerate(obj.items()):
            out.append(pad + json.dumps(str(key), ensure_ascii=False) + ": ")
            _encode(val, indent, level + 1, out)
            out.append(",\n" if k < len(obj) - 1 else "\n")
        out.append(end + "}")
    elif isinstance(obj, (list, tuple)):
        if len(obj) > 16 or all(_is_scalar(v) for v in obj):
            # number columns (and long lists) stay on one line
            text = _compact(list(obj))
            if text is not None:
                out.append(text)
                return
        if all(_is_scalar(v) for v in obj):
            out.append("[" + ",".join(_scalar(v) for v in obj) + "]")
            return
        out.append("[\n")
        for k, val in enumerate(obj):
            out.append(pad)
            _encode(val, indent, level + 1, out)
            out.append(",\n" if k < len(obj) - 1 else "\n")
        out.append(end + "]")
    else:
        out.append(_scalar(obj))


def dumps(obj, indent=1) -> str:
    """Encode ``obj`` as deterministic JSON text.

    Dicts keep insertion order, lists of scalars stay on one line, floats are written by
    ``repr`` (exact round trip), NaN and infinities as ``null``.
    """
    out = []
    _encode(obj, indent, 0, out)
    out.append("\n")
    return "".join(out)


def _column(a):
    """Row-major list of an (H, W) array."""
    a = np.asarray(a)
    if a.dtype == bool:
        return a.ravel().tolist()  # Python bools
    return a.astype(float).ravel().tolist()


def _stats(a):
    a = np.abs(np.asarray(a, dtype=float))
    if a.size == 0:
        return {"mean": None, "p95": None, "max": None}
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def history_dict(design: LensDesign) -> dict:
    """Return the relaxation history as a JSON-ready dict (one entry per iteration, 0 = initial)."""
    h = design.history
    return {
        "iteration": list(range(len(h.overlaps))),
        "overlapping_pairs": [int(v) for v in h.overlaps],
        "mean_abs_intensity_error": [float(v) for v in h.intensity_error_mean],
        "mean_abs_disparity_error": [float(v) for v in h.disparity_error_mean],
        "rows_iterations": [int(v) for v in h.rows_iterations],
        "forced_rows": int(h.forced_rows),
    }


def lens_dict(design: LensDesign, geometry=None, extra=None, *, as_fabricated=None) -> dict:
    """Return the content of ``lens.json`` as a dict (see ``docs/lens-json.md``).

    Parameters
    ----------
    design : LensDesign
    geometry : LensGeometry, optional
        Added as ``"geometry"`` through ``geometry.geometry_to_dict``.
    as_fabricated : LensGeometry, optional
        The outline the process's tool leaves (``geometry.as_fabricated``), added as
        ``"geometry"["as_fabricated"]`` in the same form (needs ``geometry``).
    extra : dict, optional
        Merged at the top level (its keys must not clash with the schema's).

    Returns
    -------
    dict
    """
    if not isinstance(design, LensDesign):
        raise InputError("lens.json needs a LensDesign; make one with design.design(...)")
    p = design.params
    H, W = design.shape
    setup = p.setup
    rows, cols = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    x = np.broadcast_to(design.pixel_x[None, :], (H, W))
    y = np.broadcast_to(design.pixel_y[:, None], (H, W))
    with np.errstate(invalid="ignore"):
        z_c = np.where(
            design.active,
            setup.screen_distance + 0.5 * design.prism_width * np.tan(np.abs(design.alpha)),
            np.nan,
        )
    derived = {"row": rows, "col": cols, "x": x, "y": y, "facet_centre_z": z_c}
    pixels = {}
    for name, (attr, _unit) in PIXEL_COLUMNS.items():
        if attr is None:
            a = derived[name]
            pixels[name] = a.ravel().tolist() if name in ("row", "col") else _column(a)
        else:
            pixels[name] = _column(getattr(design, attr))
    act = design.active
    h = design.history
    doc = {
        "format": {"name": FORMAT_NAME, "version": FORMAT_VERSION, "schema": "docs/lens-json.md"},
        "package": {"name": "anaglyph-caustics", "version": __version__},
        "units": {
            "length": "metres",
            "angle": "radians",
            "intensity": "1 (fraction of the light on the screen next to the lens at S = 1)",
            "parallax": "metres of sideways motion per metre of change of the screen distance",
            "wavelength": "metres",
        },
        "parameters": p.to_dict(),
        "material": p.material.to_dict(),
        "wavelengths": {
            "cyan_m": p.glasses.wavelength_cyan,
            "red_m": p.glasses.wavelength_red,
            "mean_m": p.glasses.wavelength_mean,
        },
        "indices": {"cyan": design.n_cyan, "red": design.n_red, "mean": design.n_mean},
        "setup": {
            "screen_plane": "z = 0",
            "screen_plane_z_m": 0.0,
            "light_direction": [0.0, 0.0, -1.0],
            "axes": "x right, y up, z from the screen towards the lens and the sun",
            "prism_lowest_point_z_m": setup.screen_distance,
            "screen_distance_m": setup.screen_distance,
            "pixel_size_m": setup.pixel_size,
            "row_height_m": setup.pixel_height,
            "image_shape": [H, W],
            "pixel_order": "row-major: index = row * W + col; row 0 is the top (largest y)",
            "pixel_x_m": design.pixel_x,
            "pixel_y_m": design.pixel_y,
            "prism_convention": (
                "each active pixel (row, col) has one prism in lens row `row`, extruded over "
                "y in [y - row_height/2, y + row_height/2]; its flat exit facet spans x in "
                "[prism_x - prism_width/2, prism_x + prism_width/2], lowest point at "
                "z = prism_lowest_point_z_m, centre at facet_centre_z, tilted by alpha "
                "(alpha > 0: high on the left, light deflected towards +x)"
            ),
            "disparity_convention": (
                "d = x_cyan - x_red; red filter over the left eye; d < 0 is in front of the "
                "screen (crossed disparity)"
            ),
        },
        "disparity_mapping": dict(design.disparity_scale),
        "statistics": {
            "active_pixels": int(act.sum()),
            "intensity_error_abs": _stats(design.intensity_error[act]),
            "disparity_error_abs": _stats(design.disparity_error[act]),
            "mean_target_intensity": float(design.target_intensity[act].mean())
            if act.any()
            else None,
            "mean_designed_intensity": float(design.designed_intensity[act].mean())
            if act.any()
            else None,
            "relaxation_iterations": int(len(h.overlaps) - 1),
            "initial_overlapping_pairs": int(h.overlaps[0]),
            "final_overlapping_pairs": int(h.overlaps[-1]),
            "forced_rows": int(h.forced_rows),
        },
        "relaxation_history": history_dict(design),
        "pixel_units": {name: unit for name, (_a, unit) in PIXEL_COLUMNS.items()},
        "pixels": pixels,
    }
    if geometry is not None:
        from ..geometry import geometry_to_dict

        doc["geometry"] = geometry_to_dict(geometry)
        if as_fabricated is not None:
            doc["geometry"]["as_fabricated"] = geometry_to_dict(as_fabricated)
    elif as_fabricated is not None:
        raise InputError("lens.json stores an as-fabricated outline only beside the geometry")
    if extra:
        clash = sorted(set(extra) & set(doc))
        if clash:
            raise InputError(f"extra keys {clash} clash with lens.json's own keys; rename them")
        doc.update(extra)
    return doc


def _check_folder(path: Path) -> Path:
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist; create it or choose another path")
    return path


def write_lens_json(path, design: LensDesign, geometry=None, extra=None, *,
                    as_fabricated=None) -> Path:
    """Write ``lens.json`` atomically (see :func:`lens_dict` and ``docs/lens-json.md``).

    Parameters
    ----------
    path : str or Path
        Output file.
    design : LensDesign
    geometry : LensGeometry, optional
    as_fabricated : LensGeometry, optional
        Stored as ``geometry.as_fabricated``.
    extra : dict, optional
        Merged at the top level.

    Returns
    -------
    Path
    """
    path = _check_folder(path)
    text = dumps(lens_dict(design, geometry, extra, as_fabricated=as_fabricated))
    with atomic_file(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return path


def read_lens_json(path) -> dict:
    """Read a ``lens.json`` (``null`` stays ``None``; see :func:`design_from_dict`).

    Raises
    ------
    InputError
        Missing or unreadable file, not JSON, or not an anaglyph-caustics lens.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(
            f"cannot read {path} ({exc.strerror}); give the lens.json of a lens folder"
        ) from exc
    try:
        d = json.loads(text)
    except ValueError as exc:
        raise InputError(f"{path} is not valid JSON ({exc}); design the lens again") from exc
    fmt = d.get("format", {}) if isinstance(d, dict) else {}
    if not isinstance(fmt, dict) or fmt.get("name") != FORMAT_NAME:
        raise InputError(
            f"{path} is not an anaglyph-caustics lens.json; give the lens.json of a lens folder"
        )
    if int(fmt.get("version", 0)) > FORMAT_VERSION:
        raise InputError(
            f"{path} has lens.json format version {fmt.get('version')}, newer than this "
            f"package's {FORMAT_VERSION}; upgrade anaglyph-caustics"
        )
    return d


def as_fabricated_from_dict(d: dict):
    """Return the as-fabricated outline stored in a ``lens.json`` dict, or ``None``.

    Parameters
    ----------
    d : dict
        :func:`read_lens_json`'s result.

    Returns
    -------
    LensGeometry or None
        ``geometry.as_fabricated`` read back with ``geometry.geometry_from_dict``; ``None``
        when the lens has none (designed for the ideal process, or before processes).
    """
    geo = d.get("geometry") if isinstance(d, dict) else None
    fab = geo.get("as_fabricated") if isinstance(geo, dict) else None
    if fab is None:
        return None
    from ..geometry import geometry_from_dict

    return geometry_from_dict(fab)


def read_as_fabricated(lens_dir):
    """Return the as-fabricated outline of a lens folder, or ``None`` when it has none.

    Parameters
    ----------
    lens_dir : str or Path
        A folder written by the design stage.

    Returns
    -------
    LensGeometry or None
    """
    return as_fabricated_from_dict(read_lens_json(Path(lens_dir) / "lens.json"))


def _array(col, shape, dtype=float):
    if dtype is bool:
        return np.asarray(col, dtype=bool).reshape(shape)
    return np.asarray([math.nan if v is None else v for v in col], dtype=float).reshape(shape)


def design_from_dict(d: dict) -> LensDesign:
    """Rebuild the :class:`LensDesign` from the dict of a ``lens.json`` (exact round trip).

    Raises
    ------
    InputError
        If a key of the schema is missing.
    """
    try:
        params = DesignParameters.from_dict(d["parameters"])
        H, W = (int(v) for v in d["setup"]["image_shape"])
        px = d["pixels"]
        arrays = {}
        for name, (attr, _unit) in PIXEL_COLUMNS.items():
            if attr is None:
                continue
            arrays[attr] = _array(px[name], (H, W), bool if attr == "active" else float)
        hd = d["relaxation_history"]
        history = RelaxationHistory(
            overlaps=np.asarray(hd["overlapping_pairs"], dtype=np.int64),
            intensity_error_mean=_array(hd["mean_abs_intensity_error"], (-1,)),
            disparity_error_mean=_array(hd["mean_abs_disparity_error"], (-1,)),
            rows_iterations=np.asarray(hd["rows_iterations"], dtype=np.int64),
            forced_rows=int(hd["forced_rows"]),
        )
        idx = d["indices"]
        return LensDesign(
            params=params,
            n_cyan=float(idx["cyan"]),
            n_red=float(idx["red"]),
            n_mean=float(idx["mean"]),
            pixel_x=_array(d["setup"]["pixel_x_m"], (W,)),
            pixel_y=_array(d["setup"]["pixel_y_m"], (H,)),
            history=history,
            disparity_scale=dict(d.get("disparity_mapping") or {}),
            **arrays,
        )
    except KeyError as exc:
        raise InputError(f"lens.json lacks the key {exc}; design the lens again") from exc


def write_history(design: LensDesign, path) -> Path:
    """Write the relaxation history: JSON for a ``.json`` path, else CSV.

    JSON: the dict of :func:`history_dict` (columns ``iteration``, ``overlapping_pairs``,
    ``mean_abs_intensity_error``, ``mean_abs_disparity_error``, plus ``rows_iterations``
    (per image row) and ``forced_rows``). CSV: one line per iteration with the first four
    columns and a header line.

    Returns
    -------
    Path
    """
    path = _check_folder(path)
    h = history_dict(design)
    if path.suffix.lower() == ".json":
        text = dumps(h)
    else:
        buf = io.StringIO()
        wr = csv.writer(buf, lineterminator="\n")
        keys = [
            "iteration",
            "overlapping_pairs",
            "mean_abs_intensity_error",
            "mean_abs_disparity_error",
        ]
        wr.writerow(keys)
        for k in range(len(h["iteration"])):
            wr.writerow(
                [repr(h[key][k]) if isinstance(h[key][k], float) else h[key][k] for key in keys]
            )
        text = buf.getvalue()
    with atomic_file(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return path
