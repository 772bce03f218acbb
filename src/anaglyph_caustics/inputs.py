"""Reading the two input images: intensity and depth cue (paper §3, "input image").

This is the only module of the package that opens image files; everything after it works
on arrays. Two images describe a caustic:

* the **intensity** I(u, v) in [0, 1] (:func:`load_intensity`): 8- or 16-bit PNG/TIFF,
  normalised by the dtype's maximum (255 or 65535), or a float ``.npy``/TIFF already in
  [0, 1]. Colour images become their luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B``
  (Rec. 709 / sRGB primaries) computed on the stored values, without undoing the sRGB
  transfer curve: a grey image stored as RGB then gives exactly its grey level, and the
  grey levels are taken as the target intensities, as the paper does. Alpha is dropped.
* the **cue** (:func:`load_cue`): a disparity, depth or parallax image in any unit
  (PNG/TIFF of any integer depth, float ``.npy``/TIFF, or Middlebury ``.pfm``), which
  :func:`anaglyph_caustics.targets.physical_targets` maps onto metres on the screen.

Every source in one place
-------------------------
:func:`resolve_inputs` is the one entry that ``design``, ``sweep``, ``demo`` and the API
use: two image files, a built-in example (:mod:`anaglyph_caustics.examples`), a stereo
photo pair (:mod:`anaglyph_caustics.stereo`, photos read by :func:`read_photo`) or a 3-D
model (:mod:`anaglyph_caustics.scene`) all become a :class:`ResolvedInputs`.

Invalid pixels of a cue
-----------------------
Middlebury marks pixels without ground truth with +inf in its ``.pfm`` files (and older
Middlebury sets with 0 in their PNGs). They are filled by :func:`fill_invalid`: in each
row, an invalid pixel takes the **farther** of the nearest valid values to its left and
to its right (the smaller value for a disparity or parallax cue, the larger for a depth
cue), the standard occlusion filling of stereo matching, since Middlebury's invalid
pixels are mostly background occluded in the other view. A pixel with a valid value on
one side only takes that one; a row with no valid pixel takes the filled values of the
nearest row that has one (the upper one on a tie).

Which values count as invalid:

* ``.pfm``: +inf is invalid and filled; NaN and -inf are errors;
* every other format: any non-finite value is an error;
* with ``invalid_zero=True`` (any format): 0 is invalid too, and filled.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._choices import check_cue_kind
from .errors import InputError

if TYPE_CHECKING:
    import numpy.typing as npt

    from .scene import Camera, SceneParameters
    from .stereo import StereoParameters

    #: A file argument.
    PathArg = str | os.PathLike[str]

__all__ = [
    "INTENSITY_EXTENSIONS",
    "CUE_EXTENSIONS",
    "LUMINANCE_WEIGHTS",
    "load_intensity",
    "load_cue",
    "read_pfm",
    "fill_invalid",
    "luminance",
    "read_photo",
    "ResolvedInputs",
    "resolve_inputs",
    "example_parameters",
    "PHOTO_EXTENSIONS",
]

INTENSITY_EXTENSIONS = (".png", ".tif", ".tiff", ".npy")
CUE_EXTENSIONS = INTENSITY_EXTENSIONS + (".pfm",)
#: Photographs of a stereo pair (JPEG too: that is what cameras and phones write).
PHOTO_EXTENSIONS = INTENSITY_EXTENSIONS + (".jpg", ".jpeg")

#: Rec. 709 / sRGB luminance weights of R, G, B.
LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)


# --------------------------------------------------------------------------- files


def _check_path(path, what, extensions) -> tuple[Path, str]:
    p = Path(os.fspath(path))
    ext = p.suffix.lower()
    if ext not in extensions:
        raise InputError(
            f"{what} file {str(p)!r} has the unknown extension {ext or '(none)'!r}; "
            f"give one of {', '.join(extensions)}"
        )
    if not p.exists():
        raise InputError(f"{what} file {str(p)!r} does not exist; check the path")
    if not p.is_file():
        raise InputError(f"{what} path {str(p)!r} is not a file; give an image file")
    try:
        with open(p, "rb"):
            pass
    except OSError as exc:
        raise InputError(
            f"cannot read the {what} file {str(p)!r} ({exc.strerror or exc}); check its "
            "permissions"
        ) from exc
    return p, ext


def _read_raw(p: Path, ext: str, what: str) -> np.ndarray:
    """Read the file's array as stored (no normalisation)."""
    try:
        if ext == ".npy":
            arr = np.load(p, allow_pickle=False)
        elif ext == ".pfm":
            arr = read_pfm(p)
        else:
            import imageio.v3 as iio

            # read the bytes ourselves: imageio leaves a file handle open when a plugin
            # fails on a corrupt file (ResourceWarning)
            arr = iio.imread(p.read_bytes(), extension=ext)
    except InputError:
        raise
    except Exception as exc:  # imageio/numpy raise many types for a corrupt file
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(
            f"{what} file {str(p)!r} cannot be read as {ext} ({msg}); "
            "check that it is a valid image of that format"
        ) from None
    arr = np.asarray(arr)
    if arr.dtype.kind not in "biuf":
        raise InputError(
            f"{what} file {str(p)!r} holds {arr.dtype} data; give numbers (integers or floats)"
        )
    if arr.size == 0:
        raise InputError(
            f"{what} file {str(p)!r} is an image with no pixels; give a non-empty image"
        )
    return arr


def _channels(arr: np.ndarray, p: Path, what: str) -> np.ndarray:
    """Bring an array to (H, W) or (H, W, C) with C in 1..4; drop a trailing size-1 axis."""
    if arr.ndim == 3 and arr.shape[-1] == 1:
        arr = arr[..., 0]
    if arr.ndim == 2:
        return arr
    if arr.ndim == 3 and arr.shape[-1] in (2, 3, 4):
        return arr
    raise InputError(
        f"{what} file {str(p)!r} has array shape {arr.shape}; give one 2-D image "
        "(H, W), or (H, W, 3|4) for colour"
    )


def _scale_of(dtype: np.dtype, p: Path, what: str) -> float | None:
    """Normalising maximum for integer images, None for floats."""
    if dtype.kind == "b":
        return 1.0
    if dtype == np.uint8:
        return 255.0
    if dtype == np.uint16:
        return 65535.0
    if dtype.kind in "iu":
        raise InputError(
            f"{what} file {str(p)!r} is {dtype} integer data; give 8- or 16-bit "
            "unsigned integers or floats in [0, 1]"
        )
    return None


def _first_index(mask: np.ndarray) -> tuple[int, int]:
    r, c = np.unravel_index(int(np.argmax(mask)), mask.shape)
    return int(r), int(c)


def luminance(rgb: npt.ArrayLike) -> np.ndarray:
    """Rec. 709 luminance of an RGB image.

    Parameters
    ----------
    rgb : array_like of shape (H, W, 3)
        Red, green, blue values (any scale; used as stored).

    Returns
    -------
    ndarray of shape (H, W), float64
        ``0.2126 R + 0.7152 G + 0.0722 B``; the weights sum to 1, so a grey pixel keeps
        its value.
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    wr, wg, wb = LUMINANCE_WEIGHTS
    return wr * rgb[..., 0] + wg * rgb[..., 1] + wb * rgb[..., 2]


def load_intensity(path: PathArg) -> np.ndarray:
    """Read the target intensity image I(u, v).

    Parameters
    ----------
    path : str or os.PathLike
        ``.png``/``.tif``/``.tiff`` (8- or 16-bit unsigned, or float) or ``.npy``.
        Integer images are divided by 255 or 65535; float images must already lie in
        [0, 1]. Colour images are converted to Rec. 709 luminance on the stored values
        (see the module notes), alpha channels are dropped.

    Returns
    -------
    ndarray of shape (H, W), float64
        Intensity in [0, 1]; row 0 is the top of the image.

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, empty image, NaN or infinite
        values, negative values, float values above 1, unsupported integer types.
    """
    what = "intensity"
    p, ext = _check_path(path, what, INTENSITY_EXTENSIONS)
    raw = _channels(_read_raw(p, ext, what), p, what)
    scale = _scale_of(raw.dtype, p, what)
    arr = raw.astype(np.float64)
    if scale is not None:
        arr /= scale
    if arr.ndim == 3:
        c = arr.shape[-1]
        arr = arr[..., 0] if c == 2 else luminance(arr[..., :3])  # (grey, alpha) or RGB(A)
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = _first_index(bad)
        raise InputError(
            f"intensity file {str(p)!r} has {int(bad.sum())} NaN or infinite values, the "
            f"first at (row {r}, col {c}); give finite intensities in [0, 1]"
        )
    if arr.min() < 0:
        r, c = _first_index(arr < 0)
        raise InputError(
            f"intensity file {str(p)!r} has {int((arr < 0).sum())} negative values (first at "
            f"(row {r}, col {c}), {arr[r, c]:.4g}); give intensities in [0, 1]"
        )
    if arr.max() > 1.0:
        r, c = _first_index(arr > 1.0)
        raise InputError(
            f"float intensity file {str(p)!r} has {int((arr > 1).sum())} values above 1 (first at "
            f"(row {r}, col {c}), {arr[r, c]:.4g}); scale a float image to [0, 1] (e.g. divide "
            "by its maximum) or save it as 8/16-bit"
        )
    return np.ascontiguousarray(arr)


def load_cue(path: PathArg, *, invalid_zero: bool = False,
             cue_kind: str = "disparity") -> np.ndarray:
    """Read the depth cue: a disparity, depth or parallax image, in any unit.

    Parameters
    ----------
    path : str or os.PathLike
        ``.png``/``.tif``/``.tiff`` (any integer depth or float), ``.npy`` or
        Middlebury ``.pfm``. Colour files are accepted only if their channels are equal
        (a grey image stored as RGB); alpha is dropped. Integers are converted to float
        as they are (no normalisation: the unit does not matter, the mapping to the
        screen is linear, see :mod:`anaglyph_caustics.targets`).
    invalid_zero : bool
        Treat the value 0 as "unknown" (older Middlebury PNGs) and fill it.
    cue_kind : {"disparity", "depth", "parallax"}
        Only decides which neighbour is "farther" when filling invalid pixels (smaller
        disparity/parallax, larger depth).

    Returns
    -------
    ndarray of shape (H, W), float64
        The cue, finite everywhere (invalid pixels filled by :func:`fill_invalid`).

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, empty image, NaN or -inf (any
        format) or +inf outside ``.pfm``, colour channels that differ, no valid pixel.
    """
    what = "cue"
    check_cue_kind(cue_kind)
    p, ext = _check_path(path, what, CUE_EXTENSIONS)
    raw = _channels(_read_raw(p, ext, what), p, what)
    arr = raw.astype(np.float64)
    if arr.ndim == 3:
        c = arr.shape[-1]
        colour = arr[..., :1] if c == 2 else arr[..., :3]
        first = colour[..., 0]
        same = np.all(
            (colour == first[..., None]) | (np.isnan(colour) & np.isnan(first[..., None]))
        )
        if not same:
            raise InputError(
                f"cue file {str(p)!r} is a colour image whose channels differ; save the "
                "disparity/depth as a single-channel (grey) image"
            )
        arr = np.array(first)
    nan = np.isnan(arr)
    neg_inf = np.isneginf(arr)
    pos_inf = np.isposinf(arr)
    if ext == ".pfm":
        bad = nan | neg_inf
        rule = "NaN and -inf are not allowed in a .pfm (only +inf marks an invalid pixel)"
    else:
        bad = nan | neg_inf | pos_inf
        rule = f"non-finite values are not allowed in a {ext} cue"
    if bad.any():
        r, c = _first_index(bad)
        raise InputError(
            f"cue file {str(p)!r} has {int(nan.sum())} NaN and {int((neg_inf | pos_inf).sum())} "
            f"infinite values, the first bad one at (row {r}, col {c}): {rule}; replace them "
            "with finite values (or +inf in a .pfm for Middlebury's invalid pixels)"
        )
    invalid = pos_inf.copy()
    if invalid_zero:
        invalid |= arr == 0
    if invalid.all():
        marker = "+inf or 0" if invalid_zero else "+inf"
        raise InputError(
            f"cue file {str(p)!r} has no valid pixel (all are {marker}); give a cue with "
            "at least one valid value"
        )
    if invalid.any():
        arr = fill_invalid(arr, invalid, cue_kind=cue_kind)
    return np.ascontiguousarray(arr)


# --------------------------------------------------------------------------- PFM

_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s")


def read_pfm(path: PathArg) -> np.ndarray:
    """Read a Portable Float Map (the format of Middlebury's disparities).

    The header is three whitespace-separated text fields: ``Pf`` (one channel) or
    ``PF`` (three channels); ``width height``; a scale whose sign gives the byte order
    (negative: little-endian, positive: big-endian; its magnitude is not used). A single
    whitespace byte ends the header, then come ``height × width × channels`` float32
    values, rows stored **bottom to top**.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.pfm`` file.

    Returns
    -------
    ndarray of shape (H, W) or (H, W, 3), float32
        Values with row 0 at the top of the image (+inf kept as is).

    Raises
    ------
    InputError
        Missing file, bad header, zero scale, or a data size that does not match.
    """
    p = Path(os.fspath(path))
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(
            f"PFM file {str(p)!r} cannot be read ({exc.strerror}); check the path"
        ) from None
    m = _PFM_HEADER.match(data[:256])
    if m is None:
        raise InputError(
            f"PFM file {str(p)!r} has no valid header ('Pf' or 'PF', width height, scale); "
            "give a Portable Float Map"
        )
    kind, w, h, scale_txt = m.group(1), int(m.group(2)), int(m.group(3)), m.group(4)
    try:
        scale = float(scale_txt)
    except ValueError:
        scale = 0.0
    if scale == 0.0 or not np.isfinite(scale):
        raise InputError(
            f"PFM file {str(p)!r} has the scale {scale_txt.decode(errors='replace')!r}; its sign "
            "must give the byte order (negative = little-endian), so it cannot be 0"
        )
    channels = 3 if kind == b"PF" else 1
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    body = data[m.end() :]
    need = w * h * channels * 4
    if w == 0 or h == 0:
        raise InputError(
            f"PFM file {str(p)!r} is an image with no pixels ({w} × {h}); give a non-empty image"
        )
    if len(body) < need:
        raise InputError(
            f"PFM file {str(p)!r} holds {len(body)} bytes of data but {w} × {h} × {channels} "
            f"float32 need {need}; the file is truncated"
        )
    arr = np.frombuffer(body[:need], dtype=dtype).reshape(h, w, channels)[::-1]
    arr = arr.astype(np.float32)
    return arr[..., 0] if channels == 1 else arr


# --------------------------------------------------------------------------- filling


def fill_invalid(cue: npt.ArrayLike, invalid: npt.ArrayLike | None = None, *,
                 cue_kind: str = "disparity") -> np.ndarray:
    """Fill invalid pixels of a cue by the farther of the nearest valid row neighbours.

    In each row an invalid pixel takes, of the nearest valid value to its left and the
    nearest valid value to its right, the one that is farther from the viewer (the
    smaller for a disparity or parallax cue, the larger for a depth cue); with a valid
    value on one side only, that one. A row without any valid pixel is a copy of the
    filled nearest row that has one (the upper one on a tie). This is the usual
    occlusion filling of stereo: Middlebury's invalid pixels are mostly background that
    the other camera does not see. Vectorised; O(H W).

    Parameters
    ----------
    cue : array_like of shape (H, W)
        The cue; values at invalid pixels are ignored.
    invalid : array_like of shape (H, W), bool, optional
        Pixels to fill; default: the non-finite ones.
    cue_kind : {"disparity", "depth", "parallax"}
        Which direction is "farther".

    Returns
    -------
    ndarray of shape (H, W), float64
        The filled cue (a new array).

    Raises
    ------
    InputError
        If the shapes differ, the cue is not 2-D, no pixel is valid, or the valid values
        are not finite.
    """
    check_cue_kind(cue_kind)
    cue = np.asarray(cue, dtype=np.float64)
    if cue.ndim != 2:
        raise InputError(
            f"the cue must be a 2-D image, got shape {cue.shape}; give an (H, W) array"
        )
    invalid = ~np.isfinite(cue) if invalid is None else np.asarray(invalid, dtype=bool)
    if invalid.shape != cue.shape:
        raise InputError(
            f"invalid-pixel mask has shape {invalid.shape} but the cue {cue.shape}; "
            "give one of the same shape"
        )
    valid = ~invalid
    if not valid.any():
        raise InputError("the cue has no valid pixel to fill from; give at least one valid value")
    if not np.all(np.isfinite(cue[valid])):
        raise InputError(
            "the cue has non-finite values outside the invalid pixels; "
            "mark them invalid or fix them"
        )
    out = cue.copy()
    if not invalid.any():
        return out
    h, w = cue.shape
    cols = np.arange(w)
    # index of the nearest valid pixel at or left of each column (-1: none)
    left = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    # index of the nearest valid pixel at or right of each column (w: none)
    right = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    lv = cue[rows, np.clip(left, 0, w - 1)]
    rv = cue[rows, np.clip(right, 0, w - 1)]
    has_l = left >= 0
    has_r = right < w
    farther = np.maximum if cue_kind == "depth" else np.minimum
    both = farther(lv, rv)
    filled = np.where(has_l & has_r, both, np.where(has_l, lv, rv))
    out = np.where(invalid, filled, cue)
    row_ok = valid.any(axis=1)
    if not row_ok.all():
        good = np.flatnonzero(row_ok)
        # nearest good row for every row; ties go to the upper (smaller index) one
        pos = np.clip(np.searchsorted(good, np.arange(h)), 1, max(len(good) - 1, 1))
        if len(good) == 1:
            nearest = np.full(h, good[0])
        else:
            below = good[pos]
            above = good[pos - 1]
            r = np.arange(h)
            nearest = np.where(np.abs(r - above) <= np.abs(below - r), above, below)
        out = out[nearest]
    return out


# --------------------------------------------------------------------------- photos


def read_photo(path: PathArg, what: str = "photo") -> np.ndarray:
    """Read a photograph as stored: (H, W) or (H, W, 3) integers or floats in [0, 1].

    Parameters
    ----------
    path : str or os.PathLike
        PNG/TIFF (8/16 bit), JPEG, or a float ``.npy`` in [0, 1].
    what : str
        Name used in error messages (``"left view"``).

    Returns
    -------
    ndarray of shape (H, W) or (H, W, 3)
        uint8, uint16 or float64 values (alpha dropped, grey+alpha becomes grey).

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, empty image, a bad array shape.
    """
    p, ext = _check_path(path, what, PHOTO_EXTENSIONS)
    arr = _channels(_read_raw(p, ext, what), p, what)
    if arr.ndim == 3:
        arr = arr[..., 0] if arr.shape[-1] == 2 else arr[..., :3]
    if arr.dtype.kind == "f":
        arr = arr.astype(np.float64)
        if not np.isfinite(arr).all() or arr.min() < 0 or arr.max() > 1:
            raise InputError(
                f"{what} file {str(p)!r} holds float values outside [0, 1]; save the photo as "
                "8/16-bit or scale it to [0, 1]"
            )
    elif arr.dtype not in (np.uint8, np.uint16):
        raise InputError(
            f"{what} file {str(p)!r} is {arr.dtype} data; give 8- or 16-bit photos"
        )
    return np.ascontiguousarray(arr)


# --------------------------------------------------------------------------- one entry


@dataclass(frozen=True)
class ResolvedInputs:
    """The two input images of a design, whatever they were made from.

    Attributes
    ----------
    intensity : ndarray of shape (H, W), float64
        Target intensity in [0, 1].
    cue : ndarray of shape (H, W), float64
        Depth cue, finite (kind ``cue_kind``).
    cue_kind : str
        ``"disparity"``, ``"depth"`` or ``"parallax"``.
    source : dict
        JSON-ready record of where the images came from (files, example, stereo pair,
        scene) and how they were made.
    maps : dict of str to ndarray of shape (H, W)
        Further per-pixel maps worth keeping with the lens (a stereo confidence map, the
        raw matched disparity, a rendered scene's normals' shading), saved as
        ``inputs/<name>.npy``.
    """

    intensity: np.ndarray
    cue: np.ndarray
    cue_kind: str
    source: dict
    maps: dict = field(default_factory=dict)


def _resize_pair(inten, cue, width, *, scale_cue: bool, maps=None):
    """Resize intensity, cue (and maps) to ``width`` px; a disparity in px scales too."""
    from skimage.transform import resize

    h0, w0 = inten.shape
    if width is None or width == w0:
        return inten, cue, dict(maps or {})
    height = max(1, int(round(h0 * width / w0)))

    def rs(a):
        return resize(a, (height, width), order=1, anti_aliasing=True, mode="reflect")

    inten = np.clip(rs(inten), 0.0, 1.0)
    cue = rs(cue) * (width / w0 if scale_cue else 1.0)
    out = {}
    for k, v in (maps or {}).items():
        v = np.asarray(v, float)
        out[k] = rs(np.nan_to_num(v)) * (width / w0 if k.endswith("disparity") else 1.0)
    return inten, cue, out


def _check_width(width, lo=8, hi=4000):
    if width is None:
        return None
    if isinstance(width, bool) or int(width) != width or not lo <= int(width) <= hi:
        raise InputError(f"width must be a whole number of pixels from {lo} to {hi}, got {width}")
    return int(width)


def resolve_inputs(intensity: PathArg | None = None, cue: PathArg | None = None, *,
                   example: str | None = None,
                   stereo: tuple[PathArg | npt.ArrayLike, PathArg | npt.ArrayLike] | None = None,
                   scene: object = None, width: int | None = None, cue_kind: str | None = None,
                   stereo_params: StereoParameters | None = None, camera: Camera | None = None,
                   scene_params: SceneParameters | None = None) -> ResolvedInputs:
    """Turn whatever the user has into an intensity image and a depth cue.

    Exactly one source is given:

    * ``intensity`` and ``cue``: two image files (:func:`load_intensity`, :func:`load_cue`);
    * ``example``: a built-in example (:func:`anaglyph_caustics.examples.load_example`);
    * ``stereo``: a pair ``(LEFT, RIGHT)`` of photo files, or of arrays; the left view's
      disparity is estimated (:func:`anaglyph_caustics.stereo.estimate_disparity`);
    * ``scene``: a 3-D model file (OBJ, PLY, STL, GLB/glTF) or the name of a built-in
      scene, rendered from ``camera`` (:func:`anaglyph_caustics.scene.render_scene`).

    Parameters
    ----------
    intensity, cue : str or os.PathLike, optional
        The two image files, same size.
    example : str, optional
        Built-in example name.
    stereo : tuple of two paths or arrays, optional
        Left and right views.
    scene : str or os.PathLike or trimesh.Trimesh, optional
        A model file, a built-in scene name, or a mesh.
    width : int, optional
        Width in pixels to resize an example or a stereo result to, or to render a scene
        at (not for two files: resize them yourself).
    cue_kind : {"disparity", "depth", "parallax"}, optional
        What the cue holds, for two files (default ``"disparity"``); an example, a stereo
        pair (disparity) and a scene (depth) set their own.
    stereo_params : StereoParameters, optional
        Matcher settings.
    camera : Camera, optional
        Scene camera (default: the scene's own or :class:`anaglyph_caustics.scene.Camera()`).
    scene_params : SceneParameters, optional
        Render settings (light, height).

    Returns
    -------
    ResolvedInputs

    Raises
    ------
    InputError
        No source or more than one, missing or bad files, images of different sizes, a
        bad stereo pair, an unreadable model.
    """
    given = {"two image files": intensity is not None or cue is not None,
             "an example": example is not None, "a stereo pair": stereo is not None,
             "a scene": scene is not None}
    n = sum(given.values())
    if n == 0:
        raise InputError(
            "give an intensity and a disparity image, a stereo pair (--stereo LEFT RIGHT), a 3-D "
            "scene (--scene MODEL) or a built-in example (--example NAME); see --help"
        )
    if n > 1:
        names = [k for k, v in given.items() if v]
        raise InputError(f"give only one input source, not {' and '.join(names)}")
    if stereo_params is not None and stereo is None:
        raise InputError("stereo settings apply only to a stereo pair (--stereo LEFT RIGHT)")
    if camera is not None and scene is None:
        raise InputError("a camera applies only to a 3-D scene (--scene MODEL)")
    if example is not None:
        from . import examples

        inten, c, info = examples.load_example(example, width=width)
        return ResolvedInputs(np.asarray(inten, float), np.asarray(c, float),
                              cue_kind or info.get("cue_kind", "disparity"),
                              {"example": example, "width": width, "info": info})
    if stereo is not None:
        return _resolve_stereo(stereo, width, cue_kind, stereo_params)
    if scene is not None:
        return _resolve_scene(scene, width, cue_kind, camera, scene_params)
    return _resolve_files(intensity, cue, width, cue_kind)


def example_parameters(params, intensity, *, keep_pixel_size: bool = False):
    """Make the caustic of a made-up image as wide as the screen distance (paper §6.1).

    An example, a stereo pair or a scene has no physical size of its own: with the
    default pixel size, the pixel size becomes ``screen_distance / W``, so that the
    caustic is as wide as the lens is far from the screen.

    Parameters
    ----------
    params : DesignParameters
        The design parameters.
    intensity : ndarray of shape (H, W)
        The resolved intensity image (only its width ``W`` is used).
    keep_pixel_size : bool
        Leave the parameters as they are (a pixel size the user gave).

    Returns
    -------
    DesignParameters
        ``params``, with ``setup.pixel_size = screen_distance / W`` when its pixel size
        was the default one (metres).

    Examples
    --------
    >>> import numpy as np
    >>> from anaglyph_caustics.parameters import DesignParameters
    >>> p = example_parameters(DesignParameters(), np.zeros((10, 40)))
    >>> round(p.setup.pixel_size / p.setup.screen_distance, 6)
    0.025
    """
    from .parameters import Setup

    s = params.setup
    if keep_pixel_size or s.pixel_size != Setup().pixel_size:
        return params
    pixel = s.screen_distance / np.shape(intensity)[1]
    return params.replace(setup=Setup(s.screen_distance, pixel, s.row_height))


def _resolve_files(intensity, cue, width, cue_kind):
    if intensity is None or cue is None:
        raise InputError(
            "give both an intensity and a disparity image (or --example NAME); see --help"
        )
    if width is not None:
        raise InputError("--width does not apply to two image files; resize your images instead")
    pi, pd = Path(os.fspath(intensity)), Path(os.fspath(cue))
    kind = cue_kind or "disparity"
    inten = load_intensity(pi)
    # the cue kind decides how invalid pixels are filled (the farther neighbour wins)
    c = load_cue(pd, cue_kind=kind)
    if inten.shape != c.shape:
        raise InputError(
            f"intensity image is {inten.shape[1]}×{inten.shape[0]} px but the disparity image is "
            f"{c.shape[1]}×{c.shape[0]} px; give images of the same size"
        )
    source = {"intensity_file": str(pi.absolute()), "disparity_file": str(pd.absolute())}
    return ResolvedInputs(inten, c, kind, source)


def _resolve_stereo(stereo, width, cue_kind, stereo_params):
    from . import stereo as stereo_mod

    if cue_kind not in (None, "disparity"):
        raise InputError(
            f"a stereo pair gives a disparity, not a {cue_kind} cue; leave out --cue-kind"
        )
    try:
        left, right = stereo
    except (TypeError, ValueError):
        raise InputError("give a stereo pair as two photos, LEFT RIGHT") from None
    source = {"stereo": {}}
    views = []
    for name, v in (("left", left), ("right", right)):
        if isinstance(v, (str, os.PathLike)):
            views.append(read_photo(v, f"{name} view"))
            source["stereo"][f"{name}_file"] = str(Path(os.fspath(v)).absolute())
        else:
            views.append(np.asarray(v))
    width = _check_width(width)
    res = stereo_mod.estimate_disparity(views[0], views[1], stereo_params)
    maps = {"stereo_confidence": res.confidence, "stereo_raw_disparity": res.raw_disparity}
    inten, c, maps = _resize_pair(res.left, res.disparity, width, scale_cue=True, maps=maps)
    info = dict(res.info)
    info["cue_unit"] = "pixels of the " + ("resized " if width else "") + "left view"
    info["width"] = width
    source["stereo"].update(info)
    return ResolvedInputs(np.ascontiguousarray(inten), np.ascontiguousarray(c), "disparity",
                          source, maps)


def _resolve_scene(scene, width, cue_kind, camera, scene_params):
    from . import scene as scene_mod

    if cue_kind not in (None, "depth"):
        raise InputError(
            f"a 3-D scene gives a depth map, not a {cue_kind} cue; leave out --cue-kind")
    width = _check_width(width)
    r = scene_mod.render_scene(scene, camera=camera, width=width, params=scene_params)
    return ResolvedInputs(r.intensity, r.depth, "depth", {"scene": r.info},
                          {"scene_coverage": r.coverage.astype(np.float64)})
