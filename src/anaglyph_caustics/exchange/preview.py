"""``preview.png``: the target beside the ideal caustic's red and cyan views and anaglyph.

The views are :func:`anaglyph_caustics.caustic.ideal_caustic` (each prism's light placed
where Eqs. 1-4 put it, at the designed intensity I_o of Eq. 7), shown as light on the wall
through the sRGB transfer function.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_file
from ..caustic import ideal_caustic
from ..design_types import LensDesign
from ..errors import InputError

__all__ = ["write_preview"]


def _srgb_encode(x):
    """Linear light in [0, 1] → sRGB display values (IEC 61966-2-1), clipped."""
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=float)), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def write_preview(design: LensDesign, path, *, supersample: int = 2) -> Path:
    """Write ``preview.png``: target intensity and disparity, red view, cyan view, anaglyph.

    The intensity images are light on the wall and are shown sRGB-encoded, like the
    simulated caustic. Deterministic byte for byte (matplotlib's Agg backend, no time
    stamp or software tag).

    Parameters
    ----------
    design : LensDesign
    path : str or Path
    supersample : int
        Grid cells per pixel of the views.

    Returns
    -------
    Path
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist; create it or choose another path")

    im = ideal_caustic(design, supersample=supersample)
    H, W = design.shape
    ext_mm = [v * 1e3 for v in im["extent"]]
    aspect_img = (ext_mm[3] - ext_mm[2]) / (ext_mm[1] - ext_mm[0])
    # panels about as wide as the views have pixels (one screen pixel per view cell up to
    # 640 px), two rows: the target above, what the lens makes below
    dpi = 100
    panel_w = min(max(W * supersample, 320), 640) / dpi
    panel_h = panel_w * aspect_img
    fig = Figure(figsize=(3 * panel_w + 1.2, 2 * panel_h + 1.6), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    disp = im["target_disparity"] * 1e3
    dmax = float(np.nanmax(np.abs(disp))) if np.isfinite(disp).any() else 1.0
    dmax = dmax if dmax > 0 else 1.0
    # the images are light on the wall (linear): shown through the sRGB transfer function,
    # as the simulated caustic is, so that both look as the wall would
    show = {k: _srgb_encode(im[k]) for k in ("target", "red", "cyan", "anaglyph")}
    panels = [
        ("target intensity (light, sRGB display)", show["target"],
         dict(cmap="gray", vmin=0, vmax=1)),
        (
            "target disparity (mm), d = x_cyan - x_red\nblue: in front of the screen, red: behind",
            disp,
            dict(cmap="RdBu_r", vmin=-dmax, vmax=dmax),
        ),
        None,
        ("red view (left eye)", show["red"], dict(cmap="gray", vmin=0, vmax=1)),
        ("cyan view (right eye)", show["cyan"], dict(cmap="gray", vmin=0, vmax=1)),
        ("anaglyph: the ideal caustic through red/cyan glasses", show["anaglyph"], {}),
    ]
    for ax, panel in zip(axes.ravel(), panels, strict=True):
        if panel is None:
            ax.set_axis_off()
            continue
        title, img, kw = panel
        h = ax.imshow(img, extent=ext_mm, interpolation="nearest", origin="upper", **kw)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x on the screen (mm)", fontsize=8)
        ax.set_ylabel("y (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
        if "disparity" in title:
            fig.colorbar(h, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=7)
    st = design.history
    act = design.active
    p = design.params
    ei = np.abs(design.intensity_error[act])
    ed = np.abs(design.disparity_error[act])
    lines = [
        f"{W} × {H} pixels of {p.setup.pixel_size * 1e3:.3g} × {p.setup.pixel_height * 1e3:.3g} mm",
        f"screen distance z_h = {p.setup.screen_distance * 1e3:.4g} mm",
        f"material {p.material.name}, λ = {p.glasses.wavelength_cyan * 1e9:.1f} / "
        f"{p.glasses.wavelength_red * 1e9:.1f} nm",
        f"mode {p.mode}, S = {p.overall_intensity:g}, ω^l = {p.error_balance:g}",
        f"max angle {np.degrees(p.max_angle):.1f}°, largest |target| "
        f"{np.abs(design.target_disparity[act]).max() * 1e3 if act.any() else 0:.3g} mm",
        f"relaxation: {int(st.overlaps[0])} overlaps, {len(st.overlaps) - 1} iterations",
        f"mean |e_i| = {ei.mean() if ei.size else 0:.4f} (95%: "
        f"{np.percentile(ei, 95) if ei.size else 0:.4f})",
        f"mean |e_d| = {ed.mean() if ed.size else 0:.4f} (95%: "
        f"{np.percentile(ed, 95) if ed.size else 0:.4f})",
        "views: designed intensity I_o on the target's scale",
    ]
    axes[0, 2].text(
        0.02,
        0.95,
        "\n".join(lines),
        va="top",
        ha="left",
        fontsize=9,
        transform=axes[0, 2].transAxes,
        family="monospace",
    )
    fig.tight_layout()
    # laid out: no engine left, so that savefig does not draw every artist once more
    # (unrendered) to lay the figure out again
    fig.set_layout_engine(None)
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})
    return path
