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
  (``colour.XYZ_to_sRGB(..., illuminant=sun_xy)``) and encoded with the sRGB transfer
  function (IEC 61966-2-1). Set ``adapt=False`` to keep the raw (D65-referred) colours.
* **Views through the filters.** The view through one filter is the radiant energy behind
  it, ``Σ e T(λ)``, relative to the direct sun seen through the same filter (= 1), shown
  as a grey image: it is what that eye sees, whatever the filter's tint.
* **Anaglyph.** Red channel = the view through the red filter, green and blue = the view
  through the cyan filter (both as above, sRGB-encoded), the usual red/cyan encoding: a
  viewer with red/cyan glasses sees each view with the matching eye.

8-bit PNGs are written with imageio. Everything here takes arrays; only
:func:`write_png` and :func:`write_gif` touch files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = [
    "CMFS_NAME",
    "cmfs",
    "spectrum_to_xyz",
    "xyz_to_xy",
    "xyz_to_srgb",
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
        interpolated in the 1 nm table of colour-science.
    """
    import colour

    table = colour.MSDS_CMFS[CMFS_NAME]
    wl_nm = np.asarray(wavelengths, dtype=float) * 1e9
    out = np.empty(wl_nm.shape + (3,))
    for k in range(3):
        out[..., k] = np.interp(wl_nm, table.wavelengths, table.values[:, k], left=0.0, right=0.0)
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
    import colour

    white = np.asarray(white_xyz, dtype=float)
    if white.shape != (3,) or not np.all(np.isfinite(white)) or white[1] <= 0:
        raise InputError(
            "white point XYZ must be 3 finite values with Y > 0 (the direct sun's XYZ)"
        )
    xyz = np.asarray(xyz, dtype=float) / white[1]
    if adapt:
        rgb = colour.XYZ_to_sRGB(
            xyz, illuminant=xyz_to_xy(white), chromatic_adaptation_transform="CAT02"
        )
    else:
        rgb = colour.XYZ_to_sRGB(xyz, chromatic_adaptation_transform=None)
    return np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0)


def grey_to_srgb(linear) -> np.ndarray:
    """Linear grey values (1 = reference white) → sRGB-encoded grey in [0, 1], same shape."""
    v = np.clip(np.nan_to_num(np.asarray(linear, dtype=float), nan=0.0), 0.0, 1.0)
    # IEC 61966-2-1 transfer function
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)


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
    return np.round(np.clip(np.asarray(img, dtype=float), 0.0, 1.0) * 255.0).astype(np.uint8)


def write_png(path, img) -> Path:
    """Write an image in [0, 1] of shape (H, W) or (H, W, 3) as an 8-bit PNG."""
    import imageio.v3 as iio

    path = Path(path)
    iio.imwrite(path, to_uint8(img), extension=".png")
    return path


def write_gif(path, frames, *, duration_s: float = 0.25) -> Path:
    """Write an animated GIF that loops forever, with a fixed frame duration.

    Parameters
    ----------
    path : str or Path
        Output file.
    frames : sequence of ndarray of shape (H, W, 3)
        Images in [0, 1]; the bytes depend on nothing but the frames.
    duration_s : float
        Display time of each frame, seconds.
    """
    import imageio.v3 as iio

    path = Path(path)
    data = np.stack([to_uint8(f) for f in frames])
    iio.imwrite(path, data, extension=".gif", duration=int(round(duration_s * 1000)), loop=0)
    return path
