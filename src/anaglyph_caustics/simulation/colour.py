"""From traced energy to pictures: CIE XYZ, sRGB, the views through the filters, anaglyph.

The paper turns its multi-spectral photon maps into sRGB "using the look up tables and
transformation from [SG31]" (§5), i.e. the CIE 1931 2° standard observer. Here:

* A spectrum ``S(λ)`` (power per unit wavelength) has tristimulus values
  ``X = Σ S(λ) x̄(λ) Δλ`` (and likewise Y, Z) with the CIE 1931 2° colour matching
  functions (CIE 015:2018, Eq. 7.1 without the normalising constant k). The tracer does
  the same sum photon by photon: every photon adds ``e · x̄(λ)`` to the X bin it lands in.
* **Exposure (physical).** An image is divided by the tristimulus value Y that the same
  screen area receives from the *direct* sun, without the lens. Y = 1 therefore means
  "as bright as the sunlit screen next to the lens"; a caustic pixel of intensity I·S = 1
  (paper, Eq. 7) is exactly that bright, and brighter concentrations clip to white.
* **White.** The eye adapts to sunlight, so the sun's own chromaticity is rendered as
  white: the XYZ values are adapted from the sun's white point to D65 with CAT02
  (what ``colour.XYZ_to_sRGB(..., illuminant=sun_xy)`` does, here with the package's copy
  of colour-science's matrices, :mod:`.tables`) and encoded with the sRGB transfer
  function (IEC 61966-2-1). Set ``adapt=False`` to keep the raw (D65-referred) colours.
* **Views through the filters.** The view through one filter is the radiant energy behind
  it, ``Σ e T(λ)``, relative to the direct sun seen through the same filter (= 1), shown
  as a grey image: it is what that eye sees, whatever the filter's tint.
* **Anaglyph.** Red channel = the view through the red filter, green and blue = the view
  through the cyan filter (both as above, sRGB-encoded), the usual red/cyan encoding: a
  viewer with red/cyan glasses sees each view with the matching eye.

8-bit PNGs and the GIF are written with Pillow. Everything here takes arrays; only
:func:`write_png` and :func:`write_gif` touch files.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = [
    "CMFS_NAME",
    "cmfs",
    "spectrum_to_xyz",
    "xyz_to_xy",
    "xyz_to_srgb",
    "xyz_to_linear_srgb_matrix",
    "grey_to_srgb",
    "anaglyph",
    "to_uint8",
    "write_png",
    "write_gif",
]

#: The colour-science name of the CIE 1931 2° standard observer.
CMFS_NAME = "CIE 1931 2 Degree Standard Observer"


def cmfs(wavelengths) -> np.ndarray:
    """CIE 1931 2° colour matching functions x̄, ȳ, z̄ at the given wavelengths.

    Parameters
    ----------
    wavelengths : array_like of shape (L,)
        Vacuum wavelengths, metres (the table covers 360-830 nm; outside it the functions
        are 0).

    Returns
    -------
    ndarray of shape (L, 3)
        x̄, ȳ, z̄ (dimensionless, ȳ = the photopic luminous efficiency V(λ)), linearly
        interpolated in the 1 nm table (colour-science's, shipped as package data).
    """
    from .tables import colour_tables

    t = colour_tables()
    wl_nm = np.asarray(wavelengths, dtype=float) * 1e9
    out = np.empty(wl_nm.shape + (3,))
    for k in range(3):
        out[..., k] = np.interp(wl_nm, t["cmfs_nm"], t["cmfs"][:, k], left=0.0, right=0.0)
    return out


def spectrum_to_xyz(wavelengths, power) -> np.ndarray:
    """Tristimulus values of a sampled spectrum (CIE 015:2018 Eq. 7.1, k = 1).

    ``X = Σ_i S(λ_i) x̄(λ_i) Δλ_i`` with trapezoidal weights Δλ_i on the given samples.

    Parameters
    ----------
    wavelengths : array_like of shape (L,)
        Increasing vacuum wavelengths, metres.
    power : array_like of shape (L,) or (..., L)
        Spectral power per unit wavelength (any unit U per metre).

    Returns
    -------
    ndarray of shape (3,) or (..., 3)
        X, Y, Z in U (the wavelength integral is taken in metres).
    """
    wl = np.asarray(wavelengths, dtype=float)
    s = np.asarray(power, dtype=float)
    if wl.ndim != 1 or wl.size < 2 or np.any(np.diff(wl) <= 0):
        raise InputError(
            "spectrum wavelengths must be an increasing 1-D array of at least 2 values"
        )
    if s.shape[-1] != wl.size:
        raise InputError(
            f"spectrum has {s.shape[-1]} values for {wl.size} wavelengths; give one per wavelength"
        )
    dw = np.empty_like(wl)
    dw[1:-1] = 0.5 * (wl[2:] - wl[:-2])
    dw[0] = 0.5 * (wl[1] - wl[0])
    dw[-1] = 0.5 * (wl[-1] - wl[-2])
    return (s * dw) @ cmfs(wl)


def xyz_to_xy(xyz) -> np.ndarray:
    """Chromaticity ``(x, y) = (X, Y)/(X + Y + Z)`` of tristimulus values of shape (..., 3)."""
    xyz = np.asarray(xyz, dtype=float)
    return xyz[..., :2] / np.sum(xyz, axis=-1, keepdims=True)


def xyz_to_srgb(xyz, white_xyz, *, adapt: bool = True) -> np.ndarray:
    """Linear XYZ image → gamma-encoded sRGB in [0, 1] with the physical exposure.

    Parameters
    ----------
    xyz : ndarray of shape (H, W, 3)
        Tristimulus values per pixel (any unit, e.g. joules·ȳ per bin).
    white_xyz : array_like of shape (3,)
        XYZ that the same bin would receive from the direct sun without the lens, in the
        unit of ``xyz``: its Y maps to 1 (see the module notes).
    adapt : bool
        Adapt from the sun's chromaticity to D65 (CAT02), so that sunlight is white.

    Returns
    -------
    ndarray of shape (H, W, 3)
        sRGB, transfer function applied, clipped to [0, 1].
    """
    white = np.asarray(white_xyz, dtype=float)
    if white.shape != (3,) or not np.all(np.isfinite(white)) or white[1] <= 0:
        raise InputError(
            "white point XYZ must be 3 finite values with Y > 0 (the direct sun's XYZ)"
        )
    xyz = np.asarray(xyz, dtype=float) / white[1]
    m = xyz_to_linear_srgb_matrix(xyz_to_xy(white) if adapt else None)
    rgb = grey_to_srgb(np.einsum("ij,...j->...i", m, xyz))  # a new array, no NaN
    return np.clip(rgb, 0.0, 1.0, out=rgb)


def _xy_to_xyz(xy) -> np.ndarray:
    """CIE xy → XYZ with Y = 1."""
    x, y = (float(v) for v in xy)
    return np.array([x / y, 1.0, (1.0 - x - y) / y])


def xyz_to_linear_srgb_matrix(white_xy=None) -> np.ndarray:
    """(3, 3) matrix from XYZ to linear sRGB, adapting ``white_xy`` to D65 first.

    The von Kries adaptation in the CAT02 cone space,
    ``M = CAT02⁻¹ · diag(LMS(D65) / LMS(white)) · CAT02`` (CIE 159:2004; colour-science's
    ``matrix_chromatic_adaptation_VonKries``), followed by the XYZ → sRGB matrix of
    IEC 61966-2-1 (colour-science's, computed from the sRGB primaries and D65).

    Parameters
    ----------
    white_xy : array_like of shape (2,), optional
        CIE xy of the light to render as white; ``None`` for no adaptation.

    Returns
    -------
    ndarray of shape (3, 3)
    """
    from .tables import colour_tables

    t = colour_tables()
    m = np.array(t["srgb_xyz_to_rgb"])
    if white_xy is None:
        return m
    cat = t["cat02"]
    lms_src = cat @ _xy_to_xyz(white_xy)
    lms_dst = cat @ _xy_to_xyz(t["srgb_white_xy"])
    adapt = np.linalg.inv(cat) @ np.diag(lms_dst / lms_src) @ cat
    return m @ adapt


def grey_to_srgb(linear) -> np.ndarray:
    """Linear grey values (1 = reference white) → sRGB-encoded grey in [0, 1], same shape."""
    x = np.asarray(linear, dtype=float)
    v = np.clip(x.reshape(-1), 0.0, 1.0)  # a copy; ±inf → 1, 0; NaN stays NaN
    v[np.isnan(v)] = 0.0
    # IEC 61966-2-1 transfer function; the power only where it applies (the dark bins
    # take the linear segment), element by element the values of the whole array's
    out = 12.92 * v
    bright = v > 0.0031308
    out[bright] = 1.055 * np.power(v[bright], 1 / 2.4) - 0.055
    return out.reshape(x.shape)


def anaglyph(view_red, view_cyan) -> np.ndarray:
    """Red/cyan anaglyph from the two views.

    Parameters
    ----------
    view_red, view_cyan : ndarray of shape (H, W)
        Linear views through the red and the cyan filter (1 = direct sun through that
        filter).

    Returns
    -------
    ndarray of shape (H, W, 3)
        sRGB in [0, 1]: R = encoded red view, G = B = encoded cyan view.
    """
    r = grey_to_srgb(view_red)
    c = grey_to_srgb(view_cyan)
    if r.shape != c.shape:
        raise InputError(
            f"red view {r.shape} and cyan view {c.shape} differ in shape; trace both on one grid"
        )
    return np.stack([r, c, c], axis=-1)


def to_uint8(img) -> np.ndarray:
    """Image in [0, 1] → uint8 (rounded), same shape."""
    v = np.clip(np.asarray(img, dtype=float), 0.0, 1.0)  # a copy, scaled and rounded in place
    v *= 255.0
    return np.rint(v, out=v).astype(np.uint8)


def write_png(path, img) -> Path:
    """Write an image in [0, 1] of shape (H, W) or (H, W, 3) as an 8-bit PNG.

    zlib level 3 (Pillow's default is 6): half the encoding time for files about a tenth
    larger, the same pixels.
    """
    from PIL import Image

    path = Path(path)
    Image.fromarray(to_uint8(img)).save(path, format="PNG", compress_level=3)
    return path


#: Most pixels of the sample that :func:`write_gif` computes its palette from.
GIF_PALETTE_SAMPLE = 40_000


def write_gif(path, frames, *, duration_s: float = 0.25) -> Path:
    """Write an animated GIF that loops forever, with a fixed frame duration.

    All frames share one palette of 256 colours: the median cut (Pillow) of a sample of
    the distinct frames, every k-th pixel in both directions with the smallest k that
    keeps the sample within :data:`GIF_PALETTE_SAMPLE` pixels, to which each frame is
    then mapped without dithering. One palette keeps the colours from flickering between
    frames; the median cut's time grows with the sample (on the demo's 9 frames of
    286 × 532: 0.3 s for every third pixel, 0.06 s for every sixth, for a mean error of
    5.93 against 5.99 levels of 255), where an adaptive palette per frame costs a large
    part of a second.

    Parameters
    ----------
    path : str or Path
        Output file.
    frames : sequence of ndarray of shape (H, W, 3)
        Images in [0, 1]; the bytes depend on nothing but the frames. A frame that appears
        several times (the same array object) is quantised once.
    duration_s : float
        Display time of each frame, seconds.
    """
    from PIL import Image

    path = Path(path)
    distinct = {}
    for f in frames:
        if id(f) not in distinct:
            img = to_uint8(f)
            if img.ndim != 3 or img.shape[2] != 3:
                raise InputError(f"GIF frames must be (H, W, 3) images, got shape {img.shape}")
            distinct[id(f)] = img
    if not distinct:
        raise InputError("a GIF needs at least one frame")
    shapes = {img.shape for img in distinct.values()}
    if len(shapes) != 1:
        raise InputError(f"GIF frames differ in shape ({sorted(shapes)}); give equal frames")
    h, w = next(iter(shapes))[:2]
    k = max(1, math.ceil(math.sqrt(len(distinct) * h * w / GIF_PALETTE_SAMPLE)))
    while len(distinct) * -(-h // k) * -(-w // k) > GIF_PALETTE_SAMPLE:
        k += 1
    sample = np.concatenate([img[::k, ::k] for img in distinct.values()], axis=0)
    palette = Image.fromarray(np.ascontiguousarray(sample)).quantize(
        256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
    )
    indexed = {
        k: Image.fromarray(img).quantize(palette=palette, dither=Image.Dither.NONE)
        for k, img in distinct.items()
    }
    seq = [indexed[id(f)] for f in frames]
    seq[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=seq[1:],
        duration=int(round(duration_s * 1000)),
        loop=0,
        optimize=False,
    )
    return path
