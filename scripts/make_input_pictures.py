"""Draw the pictures of docs/inputs.md and the tilt tolerance of docs/simulation.md.

One picture per input kind, the §6.3 remedies and the tilt tolerance. Run from the
repository root (it writes docs/img/inputs-*.png and rotation-*.png, small PNGs)::

    PYTHONPATH=src python scripts/make_input_pictures.py
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

OUT = Path("docs/img")


def _row(images, titles, cmaps, suptitle, name, width=9.0):
    n = len(images)
    h, w = np.asarray(images[0]).shape[:2]
    fig = Figure(figsize=(width, width / n * h / w + 0.6), layout="constrained")
    ax = fig.subplots(1, n)
    for a, img, t, cm in zip(np.atleast_1d(ax), images, titles, cmaps, strict=True):
        a.imshow(img, cmap=cm, interpolation="nearest")
        a.set_title(t, fontsize=8)
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle(suptitle, fontsize=9)
    _save(fig, name)


def _save(fig, name):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72)
    (OUT / name).write_bytes(buf.getvalue())
    print(f"{OUT / name}: {len(buf.getvalue()) // 1024} KiB")


def main():
    """Draw every picture into docs/img."""
    from skimage import data
    from skimage.transform import resize

    from anaglyph_caustics import remedies, scene, stereo
    from anaglyph_caustics.examples import load_example
    from anaglyph_caustics.parameters import DesignParameters, Setup
    from anaglyph_caustics.report.inputs_section import plot_depth_mappings
    from anaglyph_caustics.targets import physical_targets

    OUT.mkdir(parents=True, exist_ok=True)
    inten, depth, _ = load_example("planes", width=180)
    _row([inten, depth], ["intensity (PNG/TIFF/.npy)", "depth cue (--cue-kind depth), metres"],
         ["gray", "viridis_r"], "Two image files: INTENSITY CUE (here the built-in 'planes')",
         "inputs-files.png", width=6.0)

    left, right, truth = data.stereo_motorcycle()
    res = stereo.estimate_disparity(left, right)

    def small(a):
        return resize(np.nan_to_num(np.asarray(a, float)), (167, 247), order=1,
                      anti_aliasing=True)

    _row([small(left / 255.0), small(right / 255.0), small(res.disparity), small(res.confidence)],
         ["left photo = intensity", "right photo", "estimated disparity, px",
          "confidence"], [None, None, "magma", "viridis"],
         f"A stereo pair: --stereo LEFT RIGHT (Middlebury motorcycle; bad-2.0 "
         f"{100 * stereo.bad_pixel_rate(res.disparity, truth):.1f} %, Spearman "
         f"{stereo.rank_correlation(res.disparity, truth):.3f} against the ground truth)",
         "inputs-stereo.png", width=10.0)

    r = scene.render_scene("shapes", width=240)
    _row([r.intensity, r.depth], ["shaded intensity (Lambertian, cast shadows)",
                                  "depth along the optical axis, m"],
         ["gray", "viridis_r"], "A 3-D model: --scene MODEL (here the built-in 'shapes')",
         "inputs-scene.png", width=6.0)

    fig, _ = plot_depth_mappings("compress", 2.0)
    _save(fig, "inputs-depth-mapping.png")

    moto, disp, info = load_example("motorcycle", width=160)
    base = DesignParameters(setup=Setup(0.2, 0.2 / 160))
    t0 = physical_targets(moto, disp, base)
    t1 = physical_targets(moto, disp, base.replace(occlusion="offset"))
    lim = float(np.abs(t0.disparity).max()) * 1e3
    fig = Figure(figsize=(7.5, 2.6), layout="constrained")
    ax = fig.subplots(1, 3)
    for a, img, title in ((ax[0], t0.disparity * 1e3, "--occlusion none"),
                          (ax[1], t1.disparity * 1e3, "--occlusion offset"),
                          (ax[2], (t1.disparity - t0.disparity) * 1e3, "difference")):
        a.imshow(img, cmap="coolwarm", vmin=-lim, vmax=lim, interpolation="nearest")
        a.set_title(title, fontsize=8)
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle("Occlusion offset (§6.3): near parts move left by a·d/2, disparity in mm",
                 fontsize=9)
    _save(fig, "inputs-occlusion.png")

    shapes_and_background_pictures()

    flat = np.clip(moto, 0, 1)
    tex = remedies.add_texture(flat, 0.3)
    _row([flat, tex, remedies.flatness(flat)], ["--texture 0", "--texture 0.3",
                                                "flatness φ (where texture goes)"],
         ["gray", "gray", "viridis"], "Added texture on flat areas (§6.3)",
         "inputs-texture.png", width=7.5)

    import math

    from anaglyph_caustics.design import design
    from anaglyph_caustics.report.tilt_section import plot_tilt_tolerance

    inten, depth, _ = load_example("planes", width=48)
    for deg in (30, 40):
        p = DesignParameters(setup=Setup(0.2, 0.2 / 48), mode="rotation",
                             max_angle=math.radians(deg))
        fig, _ = plot_tilt_tolerance(design(inten, depth, p, cue_kind="depth"))
        _save(fig, f"rotation-tilt-tolerance-{deg}.png")


def shapes_and_background_pictures():
    """Draw the built-in example 'shapes' and the background layer of §6.3."""
    from anaglyph_caustics.examples import load_example
    from anaglyph_caustics.parameters import DesignParameters, Setup
    from anaglyph_caustics.report.inputs_section import eye_view_pair
    from anaglyph_caustics.targets import physical_targets, with_background_layer

    inten, depth, _ = load_example("shapes", width=240)
    _row([inten, depth], ["shaded intensity (Lambertian, cast shadows)",
                          "depth along the optical axis, m"],
         ["gray", "viridis_r"], "The built-in example --example shapes (rendered in code)",
         "inputs-shapes.png", width=6.0)

    moto, disp, _ = load_example("motorcycle", width=160)
    p = DesignParameters(setup=Setup(0.2, 0.2 / 160), occlusion="background")
    t = physical_targets(moto, disp, p)
    lt, _ = with_background_layer(t, p)
    px = p.setup.pixel_size
    (fig, _), unlit = eye_view_pair(t.intensity, t.disparity / px, lt.intensity,
                                    lt.disparity / px)
    fig.suptitle(f"Background layer (§6.3) on the motorcycle: {lt.scale['occlusion_layer_pixels']}"
                 f" background pixels; unlit view pixels {unlit['none']} → "
                 f"{unlit['background']}", fontsize=9)
    _save(fig, "inputs-occlusion-background.png")


if __name__ == "__main__":
    main()
