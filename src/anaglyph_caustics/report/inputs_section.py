"""The report's view of where the inputs came from and what §6.3's remedies did.

Shown in the "Inputs" section of ``report.html``, from the lens folder alone:

* a stereo pair's confidence map and matching figures (``inputs/stereo_confidence.npy``);
* a rendered scene's camera and model (``lens.json`` ``source.scene``);
* the depth mappings of §6.3 as curves, the design's own drawn bold, with the
  distribution of its pixels' depths;
* the occlusion offset and the added texture, each beside the targets without it
  (recomputed from ``inputs/intensity.npy`` and ``inputs/cue.npy``), and the background
  layer as the two eyes' views of the targets with and without it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..remedies import DEPTH_MAPPINGS, depth_curve
from . import layout, plots

__all__ = ["plot_depth_mappings", "input_figures"]


def plot_depth_mappings(chosen="linear", strength=2.0, *, depth_fraction=None,
                        screen_depth=0.5):
    """Plot every depth mapping t → t' (§6.3), the chosen one bold.

    Parameters
    ----------
    chosen : str
        The design's mapping.
    strength : float
        k of the compressive curves.
    depth_fraction : ndarray, optional
        The design's depth fractions f (before the mapping), for a histogram of t.
    screen_depth : float
        s.

    Returns
    -------
    fig, ax
    """
    fig = Figure(figsize=(5.2, 3.6))
    ax = fig.subplots()
    ax2 = None
    t = np.linspace(-1, 1, 401)
    for m in DEPTH_MAPPINGS:
        bold = m == chosen
        ax.plot(t, depth_curve(t, m, strength), lw=2.6 if bold else 1.0,
                label=f"{m}" + (f" (k = {strength:g})" if m != "linear" else "")
                + (" — this design" if bold else ""))
    if depth_fraction is not None and np.size(depth_fraction):
        half = max(screen_depth, 1 - screen_depth)
        tt = (np.asarray(depth_fraction, float).ravel() - screen_depth) / half
        ax2 = ax.twinx()
        counts, edges = np.histogram(tt, bins=60, range=(-1, 1))
        ax2.stairs(counts, edges, fill=True, color="0.8", zorder=0)  # one artist, not 60 bars
        ax2.set_ylabel("pixels", color="0.5")
        ax.set_zorder(ax2.get_zorder() + 1)
        ax.patch.set_visible(False)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.axvline(0, color="0.6", lw=0.6)
    ax.set_xlabel("scene depth t (−1 nearest, 0 screen, +1 farthest)")
    ax.set_ylabel("disparity d / D_max")
    ax.set_title("Depth mappings (§6.3, [DRE*12], [CHA*14])", fontsize=9, y=1.0)
    ax.legend(fontsize=7, loc="upper left")
    layout.fit_axes(ax, twin=ax2, title_size=9)
    return fig, ax


def _pair(a, b, titles, unit, cmap="gray", symmetric=False):
    fig = Figure(figsize=(7.0, 2.8))
    ax = fig.subplots(1, 2)
    lim = float(np.nanmax(np.abs([a, b]))) or 1.0
    for x, img, title in zip(ax, (a, b), titles, strict=True):
        kw = {"vmin": -lim, "vmax": lim} if symmetric else {"vmin": 0, "vmax": 1}
        im = x.imshow(img, cmap=cmap, interpolation="nearest", **kw)
        x.set_title(title, fontsize=8, y=1.0)
        x.set_xticks([])
        x.set_yticks([])
    cax = layout.axes_at(fig, 6.0, 0.1, 0.18, 2.2)
    fig.colorbar(im, cax=cax, label=unit)
    layout.place_images(fig, ax[None, :], cax, a.shape[0] / max(a.shape[1], 1), fig_w=7.0,
                        title_size=8, min_height=1.6)
    return fig, ax


def eye_view_pair(intensity, disparity_px, layered_intensity, layered_disparity_px):
    """Plot the red and cyan views of the targets without and with the background layer (§6.3).

    Parameters
    ----------
    intensity, disparity_px : ndarray of shape (H, W)
        Targets without the layer (disparity in screen pixels).
    layered_intensity, layered_disparity_px : ndarray of shape (2H, W)
        Targets with it (:func:`anaglyph_caustics.targets.with_background_layer`); each
        image row's view is the mean of its two lens rows.

    Returns
    -------
    (fig, ax)
        2 × 2: red and cyan view (rows), without and with the layer (columns).
    unlit : dict
        ``{"none": n0, "background": n1}``: view pixels without light, counted away from
        the image's sides (more than the largest |d|/2 from them).
    """
    from ..remedies import eye_views

    v0 = eye_views(intensity, disparity_px)
    v1 = [0.5 * (v[0::2] + v[1::2]) for v in eye_views(layered_intensity, layered_disparity_px)]
    w = intensity.shape[1]
    m = int(np.ceil(np.abs(disparity_px).max() / 2.0)) + 1
    inner = slice(m, max(m, w - m))
    unlit = {k: int(sum((v[:, inner] <= 0).sum() for v in views))
             for k, views in (("none", v0), ("background", v1))}
    fig = Figure(figsize=(7.0, 4.6))
    ax = fig.subplots(2, 2)
    lim = float(max(np.max(v) for v in (*v0, *v1))) or 1.0
    for j, (views, name) in enumerate(((v0, "occlusion none"), (v1, "occlusion background"))):
        for i, eye in enumerate(("red", "cyan")):
            im = ax[i, j].imshow(views[i], cmap="gray", vmin=0, vmax=lim,
                                 interpolation="nearest")
            ax[i, j].set_title(f"{eye} view, {name}", fontsize=8, y=1.0)
            ax[i, j].set_xticks([])
            ax[i, j].set_yticks([])
    cax = layout.axes_at(fig, 6.0, 0.1, 0.18, 3.6)
    fig.colorbar(im, cax=cax, label="light per pixel (target intensity)")
    layout.place_images(fig, ax, cax, v0[0].shape[0] / max(v0[0].shape[1], 1), fig_w=7.0,
                        title_size=8, min_height=3.0)
    return (fig, ax), unlit


def input_figures(lens_dir, lens, design):
    """Make the figures and texts of the input section's second part.

    Parameters
    ----------
    lens_dir : Path
        The lens folder.
    lens : dict
        ``lens.json``.
    design : LensDesign
        The design.

    Returns
    -------
    list of tuple
        ``(kind, payload, caption)``: ``kind`` ``"fig"`` with a ``(fig, ax)`` payload, or
        ``"text"`` with an HTML-safe string.
    """
    lens_dir = Path(lens_dir)
    out = []
    src = lens.get("source") or {}
    p = design.params
    conf_file = lens_dir / "inputs" / "stereo_confidence.npy"
    if "stereo" in src and conf_file.is_file():
        st = src["stereo"]
        conf = np.load(conf_file)
        out.append(("fig", plots.plot_image(conf, title="stereo confidence", cmap="viridis",
                                            unit="confidence (0..1)", vmin=0, vmax=1),
                    "Confidence of the estimated disparity: "
                    f"{100 * st.get('consistent_fraction', 0):.0f} % "
                    f"of the left view's pixels passed the left-right check; "
                    f"{st.get('feature_matches', 0)} feature matches, vertical offset "
                    f"{st.get('vertical_offset_px', 0):.2f} px, search range "
                    f"{st.get('search_range_px')} px. Dark pixels were filled from their "
                    "neighbours."))
    if "scene" in src:
        sc = src["scene"]
        cam = sc.get("camera", {})
        out.append(("text", None,
                    f"Rendered from the 3-D model {sc.get('model')} ({sc.get('triangles')} "
                    f"triangles) by ray casting with {sc.get('ray_engine')}: camera azimuth "
                    f"{np.degrees(cam.get('azimuth', 0)):.0f}°, elevation "
                    f"{np.degrees(cam.get('elevation', 0)):.0f}°, field of view "
                    f"{np.degrees(cam.get('fov', 0)):.0f}°; {100 * sc.get('coverage', 0):.0f} % of "
                    "the pixels see the model. The depth map is the cue (disparity ∝ 1/depth)."))
    f = None
    if design.active.any():
        d = np.asarray(design.target_disparity, float)[design.active]
        dmax = float(np.abs(d).max()) or 1.0
        # the scene depth t of each pixel: the mapped value d / D_max through the inverse curve
        grid = np.linspace(-1.0, 1.0, 2001)
        t = np.interp(d / dmax, depth_curve(grid, p.depth_mapping, p.depth_strength), grid)
        f = 0.5 + 0.5 * t
    out.append(("fig", plot_depth_mappings(p.depth_mapping, p.depth_strength,
                                           depth_fraction=f, screen_depth=0.5),
                "Depth mappings of §6.3: the design's curve bold, the others for comparison; "
                "grey: how many of the design's pixels lie at each scene depth."))
    cue_file, int_file = lens_dir / "inputs" / "cue.npy", lens_dir / "inputs" / "intensity.npy"
    if (p.occlusion != "none" or p.texture > 0) and cue_file.is_file() and int_file.is_file():
        from ..targets import physical_targets

        base = physical_targets(np.load(int_file).astype(float), np.load(cue_file).astype(float),
                                p.replace(occlusion="none", texture=0.0),
                                cue_kind=lens.get("cue_kind", "disparity"))
        if p.occlusion == "background":
            px = p.setup.pixel_size
            if p.texture > 0:  # the same texture as the design's, the layer the only change
                base = physical_targets(np.load(int_file).astype(float),
                                        np.load(cue_file).astype(float),
                                        p.replace(occlusion="none"),
                                        cue_kind=lens.get("cue_kind", "disparity"))
            (fig_ax, unlit) = eye_view_pair(base.intensity, base.disparity / px,
                                            design.target_intensity,
                                            design.target_disparity / px)
            out.append(("fig", fig_ax,
                        "The eyes' views of the targets without and with the background layer "
                        f"(§6.3, a = {p.occlusion_amount:g}; each pixel's light at x ∓ d/2): "
                        "the layer's background pixels fill the gaps beside near objects; "
                        "on one scale, so the layer's halving of the brightness shows. "
                        f"Unlit view pixels away from the sides: {unlit['none']} without, "
                        f"{unlit['background']} with the layer."))
        elif p.occlusion != "none":
            out.append(("fig", _pair(1e3 * base.disparity, 1e3 * design.target_disparity,
                                     ("occlusion none", f"occlusion {p.occlusion} "
                                      f"(a = {p.occlusion_amount:g})"),
                                     "disparity, mm", cmap="coolwarm", symmetric=True),
                        "Target disparity without and with the occlusion offset (§6.3): near "
                        "parts move left by a·d/2, the holes left behind take the background."))
        if p.texture > 0:
            out.append(("fig", _pair(base.intensity, design.target_intensity,
                                     ("texture 0", f"texture {p.texture:g}"), "intensity"),
                        "Target intensity without and with added texture (§6.3): flat areas get "
                        "high frequencies so they carry a depth cue."))
    return out
