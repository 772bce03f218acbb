"""The paper's remedies of §6.3: depth compression, the occlusion fixes, added texture.

Image-space steps that :func:`anaglyph_caustics.targets.physical_targets` (and, for the
background layer, :func:`anaglyph_caustics.targets.with_background_layer`) apply when
:class:`~anaglyph_caustics.parameters.DesignParameters` asks for them:

* **Depth mapping** (:func:`map_depth`). "To avoid large disparities, we also use depth
  compression (see e.g. [DRE*12] or [CHA*14])" — Didyk et al., *A luminance-contrast-aware
  disparity model and applications*, SIGGRAPH Asia 2012; Chapiro et al., *Optimizing
  stereo-to-multiview conversion for autostereoscopic displays*, Eurographics 2014. Both
  remap disparity by a monotonic curve that keeps the order of depths and the ends of the
  range but spends less of it on the extremes, where the caustic's rainbows are widest
  and blur most (§6.3, "Anaglyph Glasses"). Here the curve acts on the signed distance
  from the screen, ``t = (f - s) / s`` in front of it and ``(f - s) / (1 - s)`` behind it,
  in [-1, 1] (f the depth fraction, s the screen depth):

  * ``linear``: ``t' = t``;
  * ``compress``: ``t' = tanh(k t) / tanh(k)``, a sigmoid (slope ``k / tanh k`` > 1 at
    the screen, ``k (1 - tanh² k) / tanh k`` < 1 at the ends);
  * ``log``: ``t' = sign(t) ln(1 + k |t|) / ln(1 + k)``, which compresses the far ends
    harder than the sigmoid and expands the screen's neighbourhood most.

  k in (0, 10] is the strength (k → 0 gives ``linear``). Each curve is odd, monotonic and keeps
  t = ±1, so D_max and the order of depths stay.
* **Occlusion offset** (:func:`offset_occlusions`). "At a strong horizontal depth
  discontinuity ... the background that should be visible to one eye is missing. We
  partially addressed this problem ... by introducing a disparity dependent offset along
  x, thereby moving close parts further left". Each pixel moves by
  ``Δx = a d / 2`` (d its disparity, a the amount): near parts (d < 0) move left. The red
  filter's view (left eye) of a prism lies d/2 to the right of the cyan one's mean, so
  with a = 1 the left eye sees the input image undistorted and the whole gap appears in
  the right eye only; 0 < a < 1 shares it. Moving is a forward warp: where two pixels
  land on one, the nearer wins; a pixel that nothing lands on takes the farther of its
  nearest filled row neighbours (background, as in stereo occlusion filling).
* **Background layer** (:func:`background_layer`). "Another option is to use further
  pixels on a separate layer to add some background pixels." Each image row gets a
  second row of prisms (the layer) that holds, beside every vertical depth edge, the
  background hidden behind the near side: a pixel's red view lies at x − d/2 and its
  cyan view at x + d/2 (d in pixels), so where the disparity jumps by Δ > 0 from one
  pixel to the next, one eye's view has a gap of Δ/2 pixels between the near side and
  the background (the cyan view when the background is on the right, the red view when
  it is on the left). The layer puts n = round(a Δ/2) background pixels (a the amount)
  on the near side of the edge, at the columns next to it, with the background pixel's
  intensity and disparity; their view in that eye lands exactly in the gap. Their other
  view lands on the near side's edge, where it adds a little light: a caustic has one
  intensity for both eyes, so a pixel cannot be seen by one eye only. Where edges claim
  the same layer pixel, the farthest background wins; a layer pixel is only placed where
  the image is nearer than the background it copies (the near side that hides it).
* **Texture** (:func:`add_texture`). "Large areas with the same intensity ... may not
  [carry] enough depth cues ... This problem is resolved by adding high frequencies to
  the intensity input". Each pixel is multiplied by ``1 + A φ n`` with n = ±1 a seeded
  random pattern and ``φ = exp(-(σ/σ₀)²)`` the flatness, σ the intensity's standard
  deviation over a 5 × 5 window and σ₀ = 0.02; black pixels stay black.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError

__all__ = ["DEPTH_MAPPINGS", "OCCLUSION_MODES", "map_depth", "depth_curve", "add_texture",
           "offset_occlusions", "background_layer", "eye_views", "flatness"]

DEPTH_MAPPINGS = ("linear", "compress", "log")
OCCLUSION_MODES = ("none", "offset", "background")


def depth_curve(t, method: str = "linear", strength: float = 2.0) -> np.ndarray:
    """Map the signed screen distance t in [-1, 1] by a depth curve (see the module notes).

    Parameters
    ----------
    t : array_like
        Signed distance from the screen, -1 nearest reachable, +1 farthest.
    method : {"linear", "compress", "log"}
        The curve.
    strength : float
        k > 0.

    Returns
    -------
    ndarray, same shape as ``t``
        t', odd, monotonic, with t'(±1) = ±1.
    """
    if method not in DEPTH_MAPPINGS:
        raise InputError(
            f"depth mapping {method!r} is unknown; use one of {', '.join(DEPTH_MAPPINGS)}"
        )
    t = np.asarray(t, dtype=np.float64)
    k = float(strength)
    if not (np.isfinite(k) and 0 < k <= 10):
        raise InputError(
            f"depth mapping strength must lie in (0, 10], got {strength} (beyond 10 the curves "
            "flatten the ends to a step)"
        )
    if method == "linear":
        return t.copy()
    if method == "compress":
        return np.tanh(k * t) / np.tanh(k)
    return np.sign(t) * np.log1p(k * np.abs(t)) / np.log1p(k)


def map_depth(f, *, method: str = "linear", strength: float = 2.0,
              screen_depth: float = 0.5) -> np.ndarray:
    """Apply a depth mapping to the depth fraction f in [0, 1] (0 nearest, 1 farthest).

    Parameters
    ----------
    f : array_like of shape (H, W)
        Depth fraction.
    method, strength
        As for :func:`depth_curve`.
    screen_depth : float
        s, the depth fraction on the screen plane (a fixed point of the mapping).

    Returns
    -------
    ndarray of shape (H, W)
        The mapped depth fraction ``s + L t'((f - s) / L)``, with L = s in front of the
        screen (f < s) and L = 1 - s behind it: each side is mapped onto itself, so
        f = 0, s and 1 stay and the order of depths is kept.
    """
    f = np.asarray(f, dtype=np.float64)
    s = float(screen_depth)
    side = np.where(f < s, s, 1.0 - s)
    safe = np.where(side > 0, side, 1.0)
    out = s + side * depth_curve((f - s) / safe, method, strength)
    return np.clip(out, 0.0, 1.0)


def flatness(intensity, *, window: int = 5, flat_std: float = 0.02) -> np.ndarray:
    """``exp(-(σ/σ₀)²)``: 1 on a uniform area, 0 on a textured one, (H, W)."""
    from scipy.ndimage import uniform_filter

    i = np.asarray(intensity, dtype=np.float64)
    m = uniform_filter(i, window, mode="reflect")
    var = np.clip(uniform_filter(i * i, window, mode="reflect") - m * m, 0.0, None)
    return np.exp(-var / flat_std**2)


def add_texture(intensity, amount: float, *, seed: int = 0) -> np.ndarray:
    """Add high frequencies to the flat areas of an intensity image (§6.3).

    Parameters
    ----------
    intensity : array_like of shape (H, W)
        Intensity in [0, 1].
    amount : float
        A in [0, 1]: the largest relative change of a pixel (on a perfectly flat area).
    seed : int
        Seed of the ±1 pattern (reproducible).

    Returns
    -------
    ndarray of shape (H, W)
        ``clip(I (1 + A φ n), 0, 1)``.
    """
    a = float(amount)
    if not 0.0 <= a <= 1.0:
        raise InputError(f"texture amount must lie in [0, 1], got {amount}")
    i = np.asarray(intensity, dtype=np.float64)
    if a == 0.0:
        return i.copy()
    rng = np.random.default_rng(seed)
    n = rng.choice(np.array([-1.0, 1.0]), size=i.shape)
    return np.clip(i * (1.0 + a * flatness(i) * n), 0.0, 1.0)


def offset_occlusions(shift_px, nearness, *images):
    """Forward-warp images along x by a per-pixel shift; the nearer pixel wins (§6.3).

    Parameters
    ----------
    shift_px : ndarray of shape (H, W)
        Shift of each pixel along +x, pixels (rounded to whole pixels).
    nearness : ndarray of shape (H, W)
        Larger = nearer (decides who wins a target pixel, and which neighbour fills a
        hole: the one with the smaller nearness).
    *images : ndarray of shape (H, W)
        Images to move together (intensity, disparity, ...); ``nearness`` is moved too.

    Returns
    -------
    moved : tuple of ndarray of shape (H, W)
        ``nearness`` followed by every image, moved.
    holes : ndarray of shape (H, W), bool
        Target pixels that nothing landed on (filled from the farther neighbour).
    """
    near = np.asarray(nearness, dtype=np.float64)
    h, w = near.shape
    cols = np.arange(w)[None, :]
    tgt = np.clip(cols + np.rint(np.asarray(shift_px, dtype=np.float64)).astype(int), 0, w - 1)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    flat_t = (rows * w + tgt).ravel()
    # z-buffer: the nearest source per target pixel; among equals the leftmost source
    order = np.lexsort((np.arange(h * w), -near.ravel(), flat_t))
    first = np.ones(order.size, dtype=bool)
    first[1:] = flat_t[order[1:]] != flat_t[order[:-1]]
    win = order[first]
    src = np.full(h * w, -1)
    src[flat_t[win]] = win
    holes = (src < 0).reshape(h, w)
    if holes.any():
        src2 = src.reshape(h, w)
        has = ~holes
        left = np.maximum.accumulate(np.where(has, np.arange(w)[None, :], -1), axis=1)
        right = np.minimum.accumulate(np.where(has, np.arange(w)[None, :], w)[:, ::-1],
                                      axis=1)[:, ::-1]
        r = np.arange(h)[:, None]
        ls = np.where(left >= 0, src2[r, np.clip(left, 0, w - 1)], -1)
        rs = np.where(right < w, src2[r, np.clip(right, 0, w - 1)], -1)
        flat_near = near.ravel()
        n_l = np.where(ls >= 0, flat_near[np.maximum(ls, 0)], np.inf)
        n_r = np.where(rs >= 0, flat_near[np.maximum(rs, 0)], np.inf)
        pick = np.where(n_l <= n_r, ls, rs)  # the farther (smaller nearness) neighbour
        src = np.where(holes, pick, src2).ravel()
    moved = tuple(np.asarray(a, dtype=np.float64).ravel()[src].reshape(h, w)
                  for a in (near, *images))
    return moved, holes


def background_layer(disparity_px, *, amount: float = 1.0, active=None):
    """Where the background layer's pixels go and which pixel each copies (§6.3).

    Parameters
    ----------
    disparity_px : ndarray of shape (H, W)
        Disparity on the screen in pixels, d / p_s (larger = farther; the red view of a
        pixel lies at x - d/2, the cyan view at x + d/2).
    amount : float
        a in [0, 1]: the share of each gap that the layer fills (n = round(a Δ/2) pixels
        for a jump of Δ pixels).
    active : ndarray of shape (H, W), bool, optional
        Pixels that get a prism; only an edge between two of them opens a visible gap
        (default: every pixel).

    Returns
    -------
    source : ndarray of shape (H, W), int
        For each layer pixel, the flat index (row · W + column) of the background pixel
        it copies; -1 where the layer has no pixel.
    placed : ndarray of shape (H, W), bool
        ``source >= 0``.
    """
    a = float(amount)
    if not 0.0 <= a <= 1.0:
        raise InputError(f"occlusion amount must lie in [0, 1], got {amount}")
    d = np.asarray(disparity_px, dtype=np.float64)
    if d.ndim != 2:
        raise InputError(f"disparity must be a 2-D image (H, W), got shape {d.shape}")
    h, w = d.shape
    act = np.ones(d.shape, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    source = np.full(h * w, -1)
    if w < 2:
        return source.reshape(h, w), np.zeros((h, w), dtype=bool)
    jump = d[:, 1:] - d[:, :-1]  # > 0: the right pixel is the farther (the background)
    n = np.rint(a * np.abs(jump) / 2.0).astype(np.int64)
    n[~(act[:, :-1] & act[:, 1:])] = 0
    r, x = np.nonzero(n > 0)
    nn = n[r, x]
    right_far = jump[r, x] > 0
    src = np.where(right_far, x + 1, x)  # the background pixel at the edge
    step = np.where(right_far, -1, 1)  # from it into the near side
    edge = np.repeat(np.arange(nn.size), nn)
    k = np.arange(edge.size) - np.repeat(np.cumsum(nn) - nn, nn) + 1  # 1 .. n per edge
    col = src[edge] + step[edge] * k
    ok = (col >= 0) & (col < w)
    # only where the near side hides it: a layer pixel lies nearer than its background
    ok[ok] = d[r[edge][ok], col[ok]] < d[r[edge][ok], src[edge][ok]]
    rows = r[edge][ok]
    flat_t = rows * w + col[ok]
    flat_s = rows * w + src[edge][ok]
    if flat_t.size:
        # one source per layer pixel: the farthest background (largest d)
        order = np.lexsort((-d.ravel()[flat_s], flat_t))
        first = np.ones(order.size, dtype=bool)
        first[1:] = flat_t[order[1:]] != flat_t[order[:-1]]
        win = order[first]
        source[flat_t[win]] = flat_s[win]
    source = source.reshape(h, w)
    return source, source >= 0


def eye_views(intensity, disparity_px):
    """Splat an image's pixels into the two views through the filters (whole pixels).

    A pixel at column x with disparity d (pixels) sends its light to x - d/2 in the red
    view and to x + d/2 in the cyan view (:mod:`anaglyph_caustics.optics`' sign
    convention); light adds where two pixels land on one. A quick model of what each eye
    sees, used by the report and the tests; the tracer is the full one.

    Parameters
    ----------
    intensity : ndarray of shape (H, W)
        Light of each pixel.
    disparity_px : ndarray of shape (H, W)
        Disparity, pixels of the screen.

    Returns
    -------
    red, cyan : ndarray of shape (H, W)
        Summed intensity per screen pixel (light falling outside the image is dropped).
    """
    i = np.asarray(intensity, dtype=np.float64)
    d = np.asarray(disparity_px, dtype=np.float64)
    h, w = i.shape
    cols = np.arange(w)[None, :]
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    out = []
    for sign in (-1.0, 1.0):
        c = np.floor(cols + sign * d / 2.0 + 0.5).astype(np.int64)
        ok = (c >= 0) & (c < w)
        v = np.zeros(h * w)
        np.add.at(v, rows[ok] * w + c[ok], i[ok])
        out.append(v.reshape(h, w))
    return out[0], out[1]
