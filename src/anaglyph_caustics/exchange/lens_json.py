"""``lens.json``: everything an outside renderer needs to place the lens and check it.

The schema is documented key by key in ``docs/lens-json.md``. SI units throughout
(metres, radians). The output is deterministic: the same design gives the same bytes
(keys in a fixed order, floats written with Python's shortest round-trip ``repr``, NaN
as ``null``), and reading it back with :func:`design_from_dict` gives the design's arrays
bit for bit.

Large lenses: every array of more than :data:`SIDECAR_MIN_SIZE` numbers, wherever it sits
in the document (the per-pixel columns, the geometry's row outlines and reports, any row
set written by ``geometry.rows_to_list``), goes into the binary sidecar ``lens.npz`` next
to ``lens.json``, which keeps the parameters and the schema and refers to each array by
name (:func:`split_arrays`, :func:`join_arrays`). Writing and parsing hundreds of MB of
JSON number lists cost seconds; the sidecar's ``.npy`` members are the arrays' bytes.
:func:`read_lens_json` puts the arrays back, so every reader sees one dict.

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

from .._atomic import atomic_file
from .._stats import abs_summary
from .._version import __version__
from ..design_types import LensDesign, RelaxationHistory
from ..errors import InputError
from ..parameters import DesignParameters

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SIDECAR_SUFFIX",
    "SIDECAR_MIN_SIZE",
    "split_arrays",
    "join_arrays",
    "PIXEL_COLUMNS",
    "lens_dict",
    "dumps",
    "write_lens_json",
    "read_lens_json",
    "sidecar_path",
    "as_fabricated_from_dict",
    "read_as_fabricated",
    "design_from_dict",
    "history_dict",
    "write_history",
]

FORMAT_NAME = "anaglyph-caustics lens"
FORMAT_VERSION = 2
#: The sidecar of ``NAME.json`` is ``NAME.npz``.
SIDECAR_SUFFIX = ".npz"
#: Arrays (or number lists) with more entries than this go into the sidecar.
SIDECAR_MIN_SIZE = 64
#: Key of a reference to a sidecar array, in place of the array in ``lens.json``.
_REF = "sidecar_array"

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
    s = abs_summary(a, empty=None)
    return {k: s[k] for k in ("mean", "p95", "max")}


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


def lens_dict(design: LensDesign, geometry=None, extra=None, *, arrays: bool = False,
              as_fabricated=None) -> dict:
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
    arrays : bool
        Keep the per-pixel columns and the geometry's arrays as flat numpy arrays (NaN as
        NaN) instead of lists, for :func:`split_arrays`.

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
        a = derived[name] if attr is None else getattr(design, attr)
        if arrays:
            a = np.asarray(a)
            a = a if a.dtype in (bool, np.int64) else a.astype(np.float64, copy=False)
            pixels[name] = np.ascontiguousarray(a).ravel()
        elif name in ("row", "col"):
            pixels[name] = a.ravel().tolist()
        else:
            pixels[name] = _column(a)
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

        doc["geometry"] = geometry_to_dict(geometry, arrays=arrays)
        if as_fabricated is not None:
            doc["geometry"]["as_fabricated"] = geometry_to_dict(as_fabricated, arrays=arrays)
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


def _number_list_dtype(v):
    """Return the dtype of a list of plain numbers (None read as NaN), or None."""
    kinds = set(map(type, v))
    if kinds <= {bool}:
        return np.bool_
    if kinds <= {int}:
        return np.int64
    if kinds <= {int, float, type(None)}:
        return np.float64
    return None


def split_arrays(doc, *, min_size: int = SIDECAR_MIN_SIZE):
    """Take the large arrays out of a document, for the sidecar.

    Every numpy array and every list of plain numbers with more than ``min_size`` entries,
    at any depth of ``doc``, is replaced by a reference
    ``{"sidecar_array": NAME, "dtype": ..., "shape": [...]}``, NAME being its path in the
    document joined by ``/`` (e.g. ``pixels/alpha``, ``geometry/rows/3/x_m``). A list's
    ``None`` entries become NaN.

    Parameters
    ----------
    doc : dict
        A document as from :func:`lens_dict` (not changed).
    min_size : int
        Arrays of at most this many entries stay in the document.

    Returns
    -------
    (dict, dict)
        The document with references, and the arrays by NAME.
    """
    arrays = {}

    def walk(v, path):
        if isinstance(v, dict):
            return {k: walk(x, f"{path}/{k}" if path else str(k)) for k, x in v.items()}
        a = None
        if isinstance(v, np.ndarray) and v.size > min_size:
            a = np.ascontiguousarray(v)
        elif isinstance(v, (list, tuple)) and len(v) > min_size:
            dtype = _number_list_dtype(v)
            if dtype is not None:
                a = np.array(v, dtype=dtype)
        if a is not None:
            arrays[path] = a
            return {_REF: path, "dtype": a.dtype.str, "shape": list(a.shape)}
        if isinstance(v, (list, tuple)):
            return [walk(x, f"{path}/{k}") for k, x in enumerate(v)]
        return v

    return walk(doc, ""), arrays


def join_arrays(doc, arrays):
    """Inverse of :func:`split_arrays`: put the arrays back in place of the references.

    Raises
    ------
    InputError
        A reference names an array that ``arrays`` lacks, or of another shape or dtype.
    """

    def walk(v):
        if isinstance(v, dict):
            if _REF in v:
                name = v[_REF]
                if name not in arrays:
                    raise InputError(
                        f"the sidecar lacks the array {name!r} that lens.json refers to; "
                        "keep lens.json and lens.npz of one design together"
                    )
                a = arrays[name]
                if list(a.shape) != list(v.get("shape", a.shape)) or (
                    "dtype" in v and np.dtype(v["dtype"]) != a.dtype
                ):
                    raise InputError(
                        f"sidecar array {name!r} is {a.dtype} {list(a.shape)}, lens.json "
                        f"expects {v.get('dtype')} {v.get('shape')}; design the lens again"
                    )
                return a
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v

    return walk(doc)


def _npz_members(arrays):
    """``(name.npy, [bytes])`` zip members of an ``.npz``: header and data in one piece.

    One piece per member (below the deflater's chunk size) is deflated in this thread;
    two pieces would start a thread pool per member, thousands of them for a large lens.
    """
    members = []
    for name, a in arrays.items():
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(a))
        head.write(memoryview(a).cast("B"))
        members.append((name + ".npy", [head.getbuffer()]))
    return members


def sidecar_path(path) -> Path:
    """Return the sidecar of a ``lens.json``: the same name with :data:`SIDECAR_SUFFIX`."""
    return Path(path).with_suffix(SIDECAR_SUFFIX)


def write_lens_json(path, design: LensDesign, geometry=None, extra=None, *,
                    sidecar: bool = True, as_fabricated=None,
                    reuse_sidecar: bool = False) -> Path:
    """Write ``lens.json`` (and its sidecar) atomically (see ``docs/lens-json.md``).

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
    sidecar : bool
        Put the large arrays into ``lens.npz`` next to ``path`` (:func:`split_arrays`), a
        zip of ``.npy`` files deflated at level 1 and dated 1980-01-01, so that the same
        design gives the same bytes. ``False`` writes every array into the JSON as a list.
    reuse_sidecar : bool
        The sidecar next to ``path`` was written by an earlier call for this same design
        and geometry (with another ``extra``): keep it instead of deflating its arrays
        again. It is written anew if its members are not the arrays this document refers
        to.

    Returns
    -------
    Path
    """
    path = _check_folder(path)
    doc = lens_dict(design, geometry, extra, arrays=sidecar, as_fabricated=as_fabricated)
    side = sidecar_path(path)
    if sidecar:
        doc, arrays = split_arrays(doc)
        size = _sidecar_size(side, arrays) if reuse_sidecar else None
        if size is None:
            from .mesh_io import _zip_deflated

            parts = _zip_deflated(_npz_members(arrays))
            size = int(sum(memoryview(p).nbytes for p in parts))
            with atomic_file(side) as tmp, open(tmp, "wb") as f:
                for p in parts:
                    f.write(p)
        doc["sidecar"] = {
            "file": side.name,
            "format": "NumPy .npz: a zip of .npy files, one per array, named by its path "
            "in this document; not-a-number where the JSON would hold null",
            "arrays": len(arrays),
            "bytes": size,
        }
    text = dumps(doc)
    with atomic_file(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    if not sidecar and side.exists():
        side.unlink()  # a stale sidecar of an earlier design in this folder
    return path


def _sidecar_size(side: Path, arrays: dict) -> int | None:
    """Bytes of an existing sidecar whose members are exactly ``arrays``' names, else None."""
    import zipfile

    try:
        with zipfile.ZipFile(side) as z:
            names = z.namelist()
        return side.stat().st_size if names == [n + ".npy" for n in arrays] else None
    except (OSError, zipfile.BadZipFile):
        return None


def _read_sidecar(path: Path, d: dict) -> dict:
    info = d.get("sidecar")
    if not isinstance(info, dict) or not isinstance(info.get("file"), str):
        raise InputError(f"{path} has a broken 'sidecar' entry; design the lens again")
    side = path.parent / Path(info["file"]).name
    try:
        size = side.stat().st_size
    except OSError as exc:
        raise InputError(
            f"{path} keeps its arrays in {side.name}, which cannot be read ({exc.strerror}); "
            "copy lens.json together with its sidecar"
        ) from exc
    if "bytes" in info and size != int(info["bytes"]):
        raise InputError(
            f"{side} has {size} bytes, {path.name} expects {info['bytes']}: it belongs to "
            "another design; design the lens again"
        )
    try:
        with np.load(side, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{side} is not a readable .npz ({exc}); design the lens again") from exc
    return arrays


def read_lens_json(path) -> dict:
    """Read a ``lens.json`` with the arrays of its sidecar put back in place.

    ``null`` stays ``None``; arrays from the sidecar are numpy arrays (NaN for null);
    :func:`design_from_dict` and ``geometry.geometry_from_dict`` take either.

    Raises
    ------
    InputError
        Missing or unreadable file, not JSON, not an anaglyph-caustics lens, or a sidecar
        that is missing or belongs to another design.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(
            f"cannot read {path} ({exc.strerror}); give the lens.json of a lens folder"
        ) from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path} is not UTF-8 text; give the lens.json of a lens folder") from exc
    try:
        d = json.loads(text)
    except ValueError as exc:
        raise InputError(f"{path} is not valid JSON ({exc}); design the lens again") from exc
    except RecursionError as exc:
        raise InputError(
            f"{path} is nested too deeply to be a lens.json; design the lens again"
        ) from exc
    fmt = d.get("format", {}) if isinstance(d, dict) else {}
    if not isinstance(fmt, dict) or fmt.get("name") != FORMAT_NAME:
        raise InputError(
            f"{path} is not an anaglyph-caustics lens.json; give the lens.json of a lens folder"
        )
    version = fmt.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InputError(
            f"{path} has lens.json format version {version!r}, which is not a whole number "
            f"from 1 to {FORMAT_VERSION}; design the lens again"
        )
    if version > FORMAT_VERSION:
        raise InputError(
            f"{path} has lens.json format version {version}, newer than this "
            f"package's {FORMAT_VERSION}; upgrade anaglyph-caustics"
        )
    if "sidecar" in d:
        d = join_arrays(d, _read_sidecar(path, d))
    return d


#: Relative tolerance of the consistency checks of :func:`design_from_dict` (the values
#: are written with 17 significant digits, so a fresh file agrees to rounding).
_CONSISTENCY_RTOL = 1e-9


def _check_consistent(d: dict, params: DesignParameters, H: int, W: int) -> None:
    """Refuse a lens.json whose fields contradict each other (edited by hand, or corrupt).

    Checked: the indices against the material at the wavelengths, the wavelengths against
    the parameters, the image shape against the setup and the pixel columns.
    """
    if H < 1 or W < 1:
        raise InputError(f"lens.json's image_shape {[H, W]} is not a positive size")
    n_c, n_r, n_m = params.indices
    idx = d["indices"]
    for name, mine in (("cyan", n_c), ("red", n_r), ("mean", n_m)):
        theirs = float(idx[name])
        if not math.isclose(theirs, mine, rel_tol=_CONSISTENCY_RTOL):
            raise InputError(
                f"lens.json's index {name} = {theirs!r} disagrees with its material "
                f"{params.material.name} at its wavelengths (n = {mine!r}); the file was "
                "edited or is corrupt; design the lens again"
            )
    wl = d.get("wavelengths")
    if isinstance(wl, dict):
        g = params.glasses
        for key, mine in (("cyan_m", g.wavelength_cyan), ("red_m", g.wavelength_red)):
            if key in wl and not math.isclose(float(wl[key]), mine, rel_tol=_CONSISTENCY_RTOL):
                raise InputError(
                    f"lens.json's wavelengths.{key} = {wl[key]!r} disagrees with its "
                    f"parameters ({mine!r}); the file was edited or is corrupt; design the lens "
                    "again"
                )
    setup = d["setup"]
    for key, n in (("pixel_x_m", W), ("pixel_y_m", H)):
        if len(setup[key]) != n:
            raise InputError(
                f"lens.json's setup.{key} has {len(setup[key])} values for an image of "
                f"{W}×{H} pixels; the file is corrupt; design the lens again"
            )
    for name, col in d["pixels"].items():
        if isinstance(col, list) and len(col) != H * W:
            raise InputError(
                f"lens.json's pixel column {name!r} has {len(col)} values for {W}×{H} pixels; "
                "the file is corrupt; design the lens again"
            )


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
    if isinstance(col, np.ndarray):
        return np.array(col, dtype=float).reshape(shape)
    return np.asarray([math.nan if v is None else v for v in col], dtype=float).reshape(shape)


def design_from_dict(d: dict) -> LensDesign:
    """Rebuild the :class:`LensDesign` from the dict of a ``lens.json`` (exact round trip).

    Raises
    ------
    InputError
        If a key of the schema is missing, a value is of the wrong kind, or fields
        contradict each other (the indices and the material at the wavelengths, the
        wavelengths and the parameters, the image shape and the pixel columns).
    """
    try:
        return _design_from_dict(d)
    except InputError:
        raise
    except KeyError as exc:
        raise InputError(f"lens.json lacks the key {exc}; design the lens again") from exc
    except (TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
        raise InputError(
            f"lens.json is broken ({type(exc).__name__}: {exc}); design the lens again"
        ) from exc


def _design_from_dict(d: dict) -> LensDesign:
    if not isinstance(d, dict):
        raise InputError("lens.json does not hold an object; design the lens again")
    params = DesignParameters.from_dict(d["parameters"])
    H, W = (int(v) for v in d["setup"]["image_shape"])
    _check_consistent(d, params, H, W)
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
