"""Built-in example inputs: an intensity image and a depth cue each (paper §6.2).

* ``motorcycle``: the Middlebury 2014 "Motorcycle" pair that scikit-image ships offline
  (``skimage.data.stereo_motorcycle``, 741 × 500, down-sampled ×4 by scikit-image):
  luminance of the left view and its ground-truth disparity (pixels of the left view),
  with the invalid (+inf) pixels filled by :func:`anaglyph_caustics.inputs.fill_invalid`
  and both resized to the chosen width. The paper's Fig. 13 shows a Middlebury scene at
  400 pixels wide, hence the default width.
* ``circle``: a synthetic recreation of the paper's first example (Fig. 2, Fig. 12 left
  column), whose input images are not published: a bright uniform disc standing in front
  of a textured background plane, separated by a dark ring.
* ``planes``: a synthetic scene of planar surfaces at different depths (a back wall, a
  floor receding to it, a fronto-parallel box face, a panel tilted about the vertical
  axis and a near card), each with its own texture; the cue is a depth map in metres.
* ``shapes``: the built-in 3-D scene of :mod:`anaglyph_caustics.scene` (two boxes, two
  spheres and a torus on a chequered floor) in a room (a wider floor and a chequered back
  wall), rendered by ray casting from a fixed camera that the room fills: Lambertian
  shading with cast shadows and the depth along the optical axis in metres.

Everything is deterministic (no randomness). The synthetic examples are drawn at any
width; the suggested set-up makes the caustic image about as wide as the screen distance
(0.2 m), the paper's rule of thumb (§6.1: "z_h in the order of magnitude of the
dimensions of the actual caustic image").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError
from .inputs import fill_invalid, luminance

__all__ = ["EXAMPLES", "load_example"]

EXAMPLES: dict[str, str] = {
    "motorcycle": "Middlebury 2014 Motorcycle (ships with scikit-image): left-view luminance and "
    "ground-truth disparity, resized (default 400 px wide)",
    "circle": "the paper's first example, recreated: a bright disc in front of a textured "
    "background plane (default 48 x 48)",
    "planes": "synthetic scene of five planes at different depths (wall, floor, box, tilted "
    "panel, near card) with textures; depth cue in metres (default 120 x 80)",
    "shapes": "rendered 3-D scene: boxes, spheres and a torus on a chequered floor before a "
    "chequered wall; depth cue in metres (default 120 x 90)",
}

_SCREEN_DISTANCE = 0.2
_MOTORCYCLE_WIDTH = 741
_MIN_SYNTHETIC = 8
_MAX_SYNTHETIC = 4000


def _check_width(width, default, lo, hi, name):
    if width is None:
        return default
    if isinstance(width, bool) or not isinstance(width, (int, np.integer)):
        raise InputError(
            f"example width must be a whole number of pixels, got {width!r}; give e.g. {default}"
        )
    width = int(width)
    if not lo <= width <= hi:
        raise InputError(
            f"example {name!r} width {width} is out of range; "
            f"give a width between {lo} and {hi} pixels"
        )
    return width


def _suggested_setup(width):
    return {
        "screen_distance_m": _SCREEN_DISTANCE,
        "pixel_size_m": _SCREEN_DISTANCE / width,
        "row_height_m": _SCREEN_DISTANCE / width,
        "why": "caustic image about as wide as the screen distance (paper §6.1)",
    }


def _centres(h, w, supersample=1):
    """Normalised coordinates of (sub-)pixel centres: u along x in [0, 1), v down rows."""
    n = supersample
    v = (np.arange(h * n) + 0.5) / (h * n)
    u = (np.arange(w * n) + 0.5) / (w * n)
    return np.meshgrid(u, v)


def _box_mean(a, n):
    """Mean over n × n blocks (anti-aliasing of a supersampled image)."""
    h, w = a.shape[0] // n, a.shape[1] // n
    return a.reshape(h, n, w, n).mean(axis=(1, 3))


# --------------------------------------------------------------------------- motorcycle


def _motorcycle_left_and_disparity():
    """Return the left view (uint8, (500, 741, 3)) and its disparity (float32, NaN unknown).

    The arrays of ``skimage.data.stereo_motorcycle()`` without decoding the right view it
    also loads (and without importing ``skimage.io``, which scans its plug-ins): the files
    are read from ``skimage.data.data_dir``, where scikit-image ships them; where they are
    not, through ``stereo_motorcycle`` itself.
    """
    from skimage import data

    folder = Path(data.data_dir)
    left_png, disp_npz = folder / "motorcycle_left.png", folder / "motorcycle_disp.npz"
    if not (left_png.is_file() and disp_npz.is_file()):
        left, _right, disp = data.stereo_motorcycle()
        return left, disp
    from PIL import Image

    with Image.open(left_png) as im:
        left = np.asarray(im)
    with np.load(disp_npz) as z:
        disp = z["arr_0"]
    return left, disp


def _motorcycle(width):
    width = _check_width(width, 400, 1, _MOTORCYCLE_WIDTH, "motorcycle")
    from skimage.transform import resize

    left, disp = _motorcycle_left_and_disparity()
    h0, w0 = disp.shape
    inten = luminance(left.astype(np.float64) / 255.0)
    disp = np.asarray(disp, dtype=np.float64)
    invalid = ~np.isfinite(disp)
    disp = fill_invalid(disp, invalid, cue_kind="disparity")
    if width != w0:
        height = max(1, int(round(h0 * width / w0)))
        inten = resize(inten, (height, width), order=1, anti_aliasing=True, mode="reflect")
        disp = resize(disp, (height, width), order=1, anti_aliasing=True, mode="reflect")
        disp *= width / w0  # disparity in pixels of the resized image
    inten = np.clip(inten, 0.0, 1.0)
    info = {
        "name": "motorcycle",
        "description": EXAMPLES["motorcycle"],
        "source": "skimage.data.stereo_motorcycle() (Middlebury 2014 stereo data set, "
        "down-sampled x4 by scikit-image)",
        "credit": "D. Scharstein, H. Hirschmüller, Y. Kitajima, G. Krathwohl, N. Nesic, X. Wang, "
        "P. Westling: High-resolution stereo datasets with subpixel-accurate ground truth, "
        "GCPR 2014",
        "licence": "Middlebury stereo data sets: free for research use, cite the paper above "
        "(see scikit-image's data notes)",
        "cue_kind": "disparity",
        "cue_unit": "pixels of the resized image",
        "original_size": [int(h0), int(w0)],
        "size": [int(inten.shape[0]), int(inten.shape[1])],
        "invalid_pixels_filled": int(invalid.sum()),
        "invalid_rule": "per row, the farther (smaller disparity) of the nearest valid values "
        "left and right; done at full resolution before resizing",
        "suggested_setup": _suggested_setup(width),
    }
    return np.ascontiguousarray(inten), np.ascontiguousarray(disp), info


# --------------------------------------------------------------------------- circle


def _circle(width):
    n = _check_width(width, 48, _MIN_SYNTHETIC, _MAX_SYNTHETIC, "circle")
    ss = 4
    u, v = _centres(n, n, ss)
    r = np.hypot(u - 0.5, v - 0.5)
    radius, ring = 0.3, 0.36
    # background: a checker texture (period 1/8 of the image) so the plane has depth cues
    # (the paper, §6.3, notes that uniform areas carry none)
    checker = (np.floor(u * 8) + np.floor(v * 8)) % 2
    back = 0.3 + 0.15 * checker
    inten_ss = np.where(r < radius, 1.0, np.where(r < ring, 0.1, back))
    inten = _box_mean(inten_ss, ss)
    uc, vc = _centres(n, n)
    cue = np.where(np.hypot(uc - 0.5, vc - 0.5) < radius, 1.0, 0.0)
    info = {
        "name": "circle",
        "description": EXAMPLES["circle"],
        "source": "synthetic recreation of the paper's 'circle' example (Lancelle et al. 2016, "
        "Figs. 2 and 12); the original input images are not published",
        "credit": "anaglyph-caustics (generated in code)",
        "licence": "same as this package",
        "cue_kind": "disparity",
        "cue_unit": "relative (disc 1 = near, background 0 = far)",
        "original_size": [n, n],
        "size": [n, n],
        "scene": {
            "disc_radius": radius * n,
            "dark_ring_outer_radius": ring * n,
            "disc_intensity": 1.0,
            "ring_intensity": 0.1,
            "background_intensity": [0.3, 0.45],
        },
        "suggested_setup": _suggested_setup(n),
    }
    return np.ascontiguousarray(inten), cue, info


# --------------------------------------------------------------------------- planes


def _planes(width):
    w = _check_width(width, 120, _MIN_SYNTHETIC, _MAX_SYNTHETIC, "planes")
    h = max(1, int(round(w * 2 / 3)))
    ss = 3
    u, v = _centres(h, w, ss)
    # Inverse depth q = 1/depth (1/m) of a plane seen in perspective is affine in the image
    # coordinates, so each plane is an affine q(u, v) on its region; the nearest wins.
    q_wall = np.full_like(u, 1 / 4.0)
    horizon = 0.7
    q_floor = 1 / 4.0 + (v - horizon) / (1 - horizon) * (1 / 1.5 - 1 / 4.0)
    planes = [
        ("wall", np.ones_like(u, dtype=bool), q_wall),
        ("floor", v >= horizon, q_floor),
        ("box", (u >= 0.08) & (u < 0.38) & (v >= 0.2) & (v < 0.8), np.full_like(u, 1 / 2.5)),
        (
            "panel",
            (u >= 0.55) & (u < 0.92) & (v >= 0.12) & (v < 0.6),
            1 / 3.0 + (u - 0.55) / 0.37 * (1 / 1.2 - 1 / 3.0),
        ),
        ("card", (u >= 0.3) & (u < 0.55) & (v >= 0.55) & (v < 0.92), np.full_like(u, 1 / 1.0)),
    ]
    q = np.zeros_like(u)
    which = np.zeros(u.shape, dtype=int)
    for k, (_name, region, qk) in enumerate(planes):
        nearer = region & (qk > q)
        q = np.where(nearer, qk, q)
        which = np.where(nearer, k, which)
    # textures, one per plane, in [0.2, 1]
    bricks = 0.3 + 0.15 * (((np.floor(v * 16) % 2) * 0.5 + u * 10) % 1 < 0.85) * (
        (v * 16) % 1 < 0.8
    )
    fx, fz = (u - 0.5) / q_floor, 1 / q_floor  # floor coordinates in metres
    floor = np.where((np.floor(fx * 4) + np.floor(fz * 2)) % 2 == 0, 0.7, 0.35)
    box = np.where((u * 30) % 1 < 0.5, 0.9, 0.6)
    panel = 0.6 + 0.3 * np.sin(2 * np.pi * v * 14)
    card = np.where(np.hypot((u * 20) % 1 - 0.5, (v * 30) % 1 - 0.5) < 0.3, 0.7, 1.0)
    textures = [bricks, floor, box, panel, card]
    inten_ss = np.choose(which, textures)
    inten = np.clip(_box_mean(inten_ss, ss), 0.0, 1.0)
    # the cue at the pixel centres (no depth blending across edges)
    mid = ss // 2
    depth = 1.0 / q[mid::ss, mid::ss]
    info = {
        "name": "planes",
        "description": EXAMPLES["planes"],
        "source": "synthetic scene generated in code: back wall at 4 m, floor from 4 m to 1.5 m, "
        "box face at 2.5 m, panel tilted from 3 m to 1.2 m, card at 1 m",
        "credit": "anaglyph-caustics (generated in code)",
        "licence": "same as this package",
        "cue_kind": "depth",
        "cue_unit": "metres (scene depth)",
        "original_size": [h, w],
        "size": [h, w],
        "suggested_setup": _suggested_setup(w),
    }
    return np.ascontiguousarray(inten), np.ascontiguousarray(depth), info


# --------------------------------------------------------------------------- shapes

_MAX_SHAPES = 1000


def _shapes(width):
    import math

    from . import scene

    w = _check_width(width, 120, _MIN_SYNTHETIC, _MAX_SHAPES, "shapes")
    # 20° above the floor, looking at the objects' middle from 2.6 m: the floor and the
    # back wall fill the 50° view, so every pixel sees a lit surface
    camera = scene.Camera(elevation=math.radians(20.0), fov=math.radians(50.0),
                          target=(0.0, 0.25, -0.1), distance=2.6)
    r = scene.render_scene(scene.builtin_scene("shapes", backdrop=True), camera=camera,
                           width=w)
    h = r.intensity.shape[0]
    render = dict(r.info)
    render["model"] = "built-in scene 'shapes' with its backdrop (scene.builtin_scene)"
    info = {
        "name": "shapes",
        "description": EXAMPLES["shapes"],
        "source": "3-D scene made in code (scene.builtin_scene('shapes', backdrop=True)), "
        "rendered by ray casting (scene.render_scene): Lambertian shading with cast shadows, "
        "depth of each pixel's centre ray",
        "credit": "anaglyph-caustics (generated in code)",
        "licence": "same as this package",
        "cue_kind": "depth",
        "cue_unit": "metres (distance along the camera's optical axis)",
        "original_size": [h, w],
        "size": [h, w],
        "render": render,
        "suggested_setup": _suggested_setup(w),
    }
    return r.intensity, r.depth, info


_LOADERS = {"motorcycle": _motorcycle, "circle": _circle, "planes": _planes, "shapes": _shapes}


def load_example(name, *, width=None):
    """Load a built-in example.

    Parameters
    ----------
    name : str
        One of :data:`EXAMPLES` (``motorcycle``, ``circle``, ``planes``, ``shapes``).
    width : int, optional
        Image width in pixels (the aspect ratio is kept). ``motorcycle``: 1 to 741
        (default 400); ``circle``: 8 to 4000 (default 48, square); ``planes``: 8 to 4000
        (default 120, height 2/3 of it); ``shapes``: 8 to 1000 (default 120, height 3/4 of
        it; rendered: about 0.4 s of processor time at 200 pixels wide).

    Returns
    -------
    intensity : ndarray of shape (H, W), float64
        In [0, 1].
    cue : ndarray of shape (H, W), float64
        Finite; its kind is ``info["cue_kind"]`` (pass it to
        :func:`anaglyph_caustics.targets.physical_targets`).
    info : dict
        JSON-ready: ``name``, ``description``, ``source``, ``credit``, ``licence``,
        ``cue_kind``, ``cue_unit``, ``original_size`` and ``size`` ([H, W]) and
        ``suggested_setup`` (``screen_distance_m``, ``pixel_size_m``, ``row_height_m``).

    Raises
    ------
    InputError
        Unknown name (the message lists the names) or a width out of range.
    """
    key = str(name).strip().lower()
    if key not in _LOADERS:
        raise InputError(f"unknown example {name!r}; choose one of {', '.join(EXAMPLES)}")
    return _LOADERS[key](width)
