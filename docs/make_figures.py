"""Make the figures of the documentation into ``docs/img/``.

    python docs/make_figures.py

* ``setup.png`` -- the physical set-up (docs/physical-setup.md): sun, lens, screen and
  glasses, to scale in height, with two prisms and the red and cyan rays they send, traced
  with Snell's law (Eqs. 1-2) for PMMA at the default design wavelengths.
* ``disparity-vs-angle.png`` -- the disparity a prism makes against its facet angle, for
  the preset materials (the report's plot for one material).
* ``demo-result.png`` (only with ``--demo DIR``, a folder written by
  ``anaglyph-caustics demo``) -- the ideal and the photon-traced anaglyph caustic side by
  side, for the README.

The numbers come from the package (materials, optics), so the figures stay true to it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Rectangle

from anaglyph_caustics import optics
from anaglyph_caustics.materials import MATERIALS, Glasses
from anaglyph_caustics.report.plots import fig_to_png

IMG = Path(__file__).resolve().parent / "img"


def _exit_ray(alpha, n):
    """Direction (dx, dz) of a vertical ray leaving a facet tilted by alpha (Snell, Eq. 1)."""
    beta = math.asin(n * math.sin(alpha))
    dev = beta - alpha  # deviation from the vertical, towards +x for alpha > 0
    return math.sin(dev), -math.cos(dev)


def setup_figure():
    """Draw the set-up: sun above, lens of prisms at z_h, screen at z = 0, viewer."""
    glasses = Glasses()
    n_c, n_r, _ = glasses.indices(MATERIALS["pmma"])
    z_h = 0.2
    fig = Figure(figsize=(10, 6.2), layout="constrained")
    ax = fig.subplots()
    # screen
    ax.add_patch(Rectangle((-0.02, -0.012), 0.40, 0.012, color="0.85"))
    ax.text(-0.015, -0.03, "screen (z = 0): a white wall or card", ha="left", fontsize=9)
    # lens: flat top, two prisms at the bottom, drawn enlarged ×4 in thickness for clarity
    top = z_h + 0.03
    prisms = [(0.06, math.radians(30.0)), (0.13, math.radians(38.0))]
    w = 0.03
    outline = [(0.03, top), (0.03, z_h + 0.012)]
    for xc, a in prisms:
        x0, x1 = xc - w / 2, xc + w / 2
        outline += [(x0, z_h + 0.012), (x0, z_h + w * math.tan(a)), (x1, z_h)]
        outline += [(x1, z_h + 0.012)]
    outline += [(0.18, z_h + 0.012), (0.18, top)]
    ax.add_patch(Polygon(outline, closed=True, fc=(0.75, 0.88, 1.0, 0.6), ec="tab:blue"))
    ax.text(0.185, top - 0.006, "lens (PMMA): flat top, one prism per pixel\n"
            f"lowest points at z_h = {1e3 * z_h:.0f} mm", fontsize=9, va="top")
    # sunlight
    for x in np.linspace(0.045, 0.145, 6):
        ax.add_patch(FancyArrowPatch((x, top + 0.06), (x, top), arrowstyle="-|>",
                                     mutation_scale=8, color="goldenrod", lw=1))
    ax.add_patch(Circle((0.095, top + 0.085), 0.012, color="gold"))
    ax.text(0.112, top + 0.083, "sun: parallel light, 0.53° wide, from straight above",
            fontsize=9, va="center")
    # rays from each facet's centre, red and cyan, to the screen
    for xc, a in prisms:
        zc = z_h + 0.5 * w * math.tan(a)
        land = {}
        for n, colour, name in ((n_r, "red", "red"), (n_c, "darkcyan", "cyan")):
            dx, dz = _exit_ray(a, n)
            t = zc / -dz
            x_s = xc + t * dx
            land[name] = x_s
            ax.plot([xc, x_s], [zc, 0.0], color=colour, lw=1.2)
        d = land["cyan"] - land["red"]
        ax.annotate("", xy=(land["cyan"], -0.004), xytext=(land["red"], -0.004),
                    arrowprops={"arrowstyle": "<->", "lw": 0.8})
        ax.text(0.5 * (land["red"] + land["cyan"]), -0.022,
                f"α = {math.degrees(a):.0f}°\nd = {1e3 * d:.1f} mm", ha="center", fontsize=8)
    # viewer with glasses
    vx, vy = 0.33, 0.14
    ax.add_patch(Circle((vx, vy), 0.016, fc="w", ec="k"))
    ax.add_patch(Rectangle((vx - 0.0155, vy + 0.002), 0.013, 0.007, color="red"))
    ax.add_patch(Rectangle((vx + 0.0015, vy + 0.002), 0.013, 0.007, color="cyan"))
    ax.text(vx, vy - 0.025, "viewer with red/cyan glasses\n(red filter on the left eye)\n"
            "looks at the screen", ha="center", fontsize=8, va="top")
    ax.set_xlim(-0.02, 0.38)
    ax.set_ylim(-0.04, top + 0.11)
    ax.set_aspect("equal")
    ax.set_xlabel("x, m (to the viewer's right)")
    ax.set_ylabel("z, m (height above the screen)")
    dtm = optics.max_theoretical_disparity(n_c, n_r, z_h)
    ax.set_title("Anaglyph caustic set-up (paper Fig. 3); rays traced with Snell's law, "
                 f"n_cyan = {n_c:.4f}, n_red = {n_r:.4f}; d_tm = {1e3 * dtm:.1f} mm "
                 "(Eq. 6)\nlens thickness drawn enlarged", fontsize=9)
    return fig, ax


def disparity_figure():
    """Disparity against facet angle for every preset material at z_h = 200 mm."""
    glasses = Glasses()
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    for name, mat in MATERIALS.items():
        n_c, n_r, _ = glasses.indices(mat)
        crit = float(optics.critical_angle(n_c))
        a = np.linspace(0, crit * (1 - 1e-4), 400)
        line, = ax.plot(np.degrees(a), 1e3 * np.asarray(optics.disparity(a, n_c, n_r, 0.2)),
                        label=f"{name} (critical angle {math.degrees(crit):.1f}°)")
        ax.axvline(math.degrees(crit), color=line.get_color(), ls=":", lw=0.8)
    ax.axvline(40, color="k", ls="--", lw=0.8, label="default max angle 40°")
    ax.set_ylim(0, 30)
    ax.set_xlabel("facet angle α, degrees")
    ax.set_ylabel("disparity d, mm at z_h = 200 mm")
    ax.set_title("Disparity of one prism (Eqs. 1-4), λ = 486.1 / 656.3 nm", fontsize=10)
    ax.legend(fontsize=8)
    return fig, ax


def demo_figure(folder):
    """Show the demo's simulated anaglyph beside its target intensity and ideal caustic."""
    import imageio.v3 as iio

    folder = Path(folder)
    sim = iio.imread(folder / "simulation" / "anaglyph.png")
    from anaglyph_caustics.caustic import ideal_caustic
    from anaglyph_caustics.exchange.lens_json import design_from_dict, read_lens_json
    from anaglyph_caustics.exchange.preview import _srgb_encode

    images = ideal_caustic(design_from_dict(read_lens_json(folder / "lens.json")))
    h, w = sim.shape[:2]
    fig = Figure(figsize=(12, 12 * h / w / 3 + 0.5), layout="constrained")
    ax = fig.subplots(1, 3)
    # all three as light on the wall, sRGB-encoded like the simulation's PNG
    ax[0].imshow(_srgb_encode(images["target"]), cmap="gray", vmin=0, vmax=1)
    ax[0].set_title("target intensity")
    ax[1].imshow(_srgb_encode(images["anaglyph"]))
    ax[1].set_title("ideal anaglyph caustic of the designed prisms")
    ax[2].imshow(sim)
    ax[2].set_title("photon-traced caustic through the filters")
    for a in ax:
        a.set_xticks([])
        a.set_yticks([])
    return fig, ax


def main(argv=None):
    """Write every figure into docs/img/."""
    import argparse

    p = argparse.ArgumentParser(description="Make the documentation's figures.")
    p.add_argument("--demo", metavar="DIR", help="a demo folder, for demo-result.png")
    args = p.parse_args(argv)
    IMG.mkdir(exist_ok=True)
    if args.demo:
        fig, _ = demo_figure(args.demo)
        (IMG / "demo-result.png").write_bytes(fig_to_png(fig, dpi=100))
        print(f"wrote {IMG / 'demo-result.png'}")
    for name, make in (("setup.png", setup_figure), ("disparity-vs-angle.png",
                                                      disparity_figure)):
        fig, _ = make()
        (IMG / name).write_bytes(fig_to_png(fig, dpi=110))
        print(f"wrote {IMG / name}")


if __name__ == "__main__":
    main()
