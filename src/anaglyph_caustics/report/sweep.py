"""The parameter study of the paper's Fig. 14: previews over S and ω^l.

A design is relaxed again (:func:`anaglyph_caustics.design.relax_again`, a fraction of a
second per run) for every pair of the overall intensity S (Eq. 7) and the error balance
ω^l (§4, relaxation), and the ideal caustic of each is shown in a grid, labelled with its
mean local intensity error |e_i^l| (Eq. 10) and disparity error |e_d^l| (Eq. 11), so that
a user can choose a balance by looking. Output folder (written atomically):

* ``sweep.png`` -- the grid of anaglyph previews (rows ω^l, columns S);
* ``sweep_errors.png`` -- mean errors against S, one line per ω^l;
* ``sweep.json`` -- the table: S, ω^l, mean/95th percentile/max of both errors, overlaps
  at the start, iterations.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .._atomic import PACKAGE_NAME, atomic_folder
from .._stats import abs_summary
from .._version import __version__
from ..errors import InputError
from . import plots

__all__ = ["run_sweep", "sweep_table", "sweep_tile", "plot_sweep_grid", "DEFAULT_INTENSITIES",
           "DEFAULT_ERROR_BALANCES"]

#: Default values of S (Fig. 14 left spans dark to over-bright).
DEFAULT_INTENSITIES = (0.5, 1.0, 1.5, 2.0)
#: Default values of ω^l (Fig. 14 right).
DEFAULT_ERROR_BALANCES = (0.5, 0.8, 0.9, 0.97)


def _check_values(intensities, balances):
    s = tuple(float(v) for v in intensities)
    w = tuple(float(v) for v in balances)
    if not s or any(not (math.isfinite(v) and v > 0) for v in s):
        raise InputError(f"sweep intensities S {list(s)} must be positive numbers, e.g. 0.5,1,2")
    if not w or any(not (0 < v < 1) for v in w):
        raise InputError(
            f"sweep error balances ω^l {list(w)} must lie strictly between 0 and 1, e.g. 0.8,0.9"
        )
    if len(s) * len(w) > 64:
        raise InputError(f"a sweep of {len(s)} × {len(w)} runs is too large; give at most 64 pairs")
    return s, w


def sweep_tile(images, overall_intensity):
    """Anaglyph tile (H, W, 3) in [0, 1] at the caustic's physical brightness.

    ``ideal_caustic`` gives the red and cyan views in designed intensity I_o, on the
    target's scale; the light on the screen relative to the sunlit screen beside the lens
    is S·I_o (Eq. 7: at S = 1 the brightest target pixel is as bright as the sunlit
    screen), so the tiles of a larger S are brighter, as in Fig. 14, and saturate above 1.
    """
    s = float(overall_intensity)
    red = s * np.asarray(images["red"], float)
    cyan = s * np.asarray(images["cyan"], float)
    return np.clip(np.stack([red, cyan, cyan], axis=-1), 0.0, 1.0)


def _sweep_cell(design, s, w):
    """One cell of the sweep: ``(entry, tile)`` of the design relaxed again with S, ω^l."""
    from ..caustic import ideal_caustic
    from ..design import relax_again

    d = relax_again(design, overall_intensity=s, error_balance=w)
    ei = abs_summary(d.intensity_error, d.active, empty=0.0)
    ed = abs_summary(d.disparity_error, d.active, empty=0.0)
    ov = np.asarray(d.history.overlaps)
    entry = {
        "overall_intensity": s,
        "error_balance": w,
        "intensity_error": {k: ei[k] for k in ("mean", "p95", "max")},
        "disparity_error": {k: ed[k] for k in ("mean", "p95", "max")},
        "initial_overlaps": int(ov[0]) if ov.size else 0,
        "iterations": int(ov.size - 1),
    }
    return entry, sweep_tile(ideal_caustic(d), s)


def sweep_table(design, overall_intensities=DEFAULT_INTENSITIES,
                error_balances=DEFAULT_ERROR_BALANCES, *, client=None):
    """Relax ``design`` again for every (ω^l, S) pair.

    Parameters
    ----------
    design : LensDesign
        A design (its targets are kept; only S and ω^l change).
    overall_intensities : sequence of float, length NS
        S values (> 0).
    error_balances : sequence of float, length NW
        ω^l values in (0, 1).
    client : distributed.Client, optional
        Run the cells (units of work) on this Dask cluster; the result is the same.

    Returns
    -------
    entries : list of dict
        One per pair, row-major over (ω^l, S): ``overall_intensity``, ``error_balance``,
        ``intensity_error`` and ``disparity_error`` (each ``mean``, ``p95``, ``max`` of
        the absolute value over the active pixels), ``initial_overlaps``, ``iterations``.
    tiles : list of ndarray of shape (H', W', 3)
        The anaglyph previews at physical brightness (:func:`sweep_tile`), same order.
    """
    s_vals, w_vals = _check_values(overall_intensities, error_balances)
    pairs = [(s, w) for w in w_vals for s in s_vals]
    if client is None:
        cells = [_sweep_cell(design, s, w) for s, w in pairs]
    else:
        d = client.scatter(design, broadcast=True)
        cells = client.gather([client.submit(_sweep_cell, d, s, w, pure=True)
                               for s, w in pairs])
    return [c[0] for c in cells], [c[1] for c in cells]


def plot_sweep_grid(entries, tiles, overall_intensities, error_balances):
    """Plot the grid of previews, rows ω^l and columns S, each labelled with its errors.

    Returns
    -------
    fig, ax
        ``ax`` has shape (NW, NS).
    """
    ns, nw = len(overall_intensities), len(error_balances)
    h, w = tiles[0].shape[:2]
    tile_w = 3.0
    fig = Figure(figsize=(tile_w * ns, (tile_w * h / w + 0.55) * nw + 0.4), layout="constrained")
    ax = np.atleast_2d(fig.subplots(nw, ns, squeeze=False))
    for k, (e, t) in enumerate(zip(entries, tiles, strict=True)):
        a = ax[k // ns, k % ns]
        a.imshow(t, interpolation="nearest")
        a.set_xticks([])
        a.set_yticks([])
        a.set_title(f"S = {e['overall_intensity']:g}, ω^l = {e['error_balance']:g}\n"
                    f"|e_i| {100 * e['intensity_error']['mean']:.1f} %  "
                    f"|e_d| {100 * e['disparity_error']['mean']:.1f} %", fontsize=8)
    fig.suptitle("Ideal anaglyph caustics over S (columns) and ω^l (rows), cf. Fig. 14,\n"
                 "at their brightness relative to the sunlit screen; mean local errors "
                 "(Eqs. 10, 11)", fontsize=9)
    return fig, ax


def _load_design(lens_dir, intensity, disparity, example, width, params, cue_kind, stages,
                 sources=None):
    from ..parameters import DesignParameters

    if lens_dir is not None:
        from ..exchange.lens_folder import read_lens_folder

        with stages.stage("read inputs"):
            return read_lens_folder(lens_dir, geometry="skip").design
    from .. import design as design_mod
    from ..inputs import example_parameters, resolve_inputs

    params = params if params is not None else DesignParameters()
    with stages.stage("read inputs"):
        res = resolve_inputs(intensity, disparity, example=example, width=width,
                             cue_kind=cue_kind, **(sources or {}))
        if example is not None or sources:
            params = example_parameters(params, res.intensity)
    with stages.stage("design"):
        return design_mod.design(res.intensity, res.cue, params, cue_kind=res.cue_kind)


def run_sweep(lens_dir=None, *, intensity=None, disparity=None, example=None, width=None,
              params=None, cue_kind=None, out=None, overall_intensities=None,
              error_balances=None, overwrite=False, stages=None, sources=None,
              scheduler=None) -> Path:
    """Run the S × ω^l sweep and write its folder (see the module docstring).

    Parameters
    ----------
    lens_dir : str or Path, optional
        A lens folder whose design is relaxed again; otherwise the inputs (``intensity``
        and ``disparity`` files, or ``example``) are designed first with ``params``.
    out : str or Path, optional
        Output folder; default ``lens_dir/sweep`` (required without ``lens_dir``).
    overall_intensities, error_balances : sequence of float, optional
        Grid values (defaults :data:`DEFAULT_INTENSITIES`, :data:`DEFAULT_ERROR_BALANCES`).
    overwrite : bool
        Replace an existing output folder.
    sources : dict, optional
        A stereo pair or a scene instead (keyword arguments of
        :func:`anaglyph_caustics.inputs.resolve_inputs`).
    scheduler : str or distributed.Client, optional
        Relax the cells on a Dask cluster (address ``tcp://host:8786`` or a client).

    Returns
    -------
    Path
        The output folder.
    """
    from ..stages import Stages

    stages = stages if stages is not None else Stages()
    s_vals, w_vals = _check_values(overall_intensities or DEFAULT_INTENSITIES,
                                   error_balances or DEFAULT_ERROR_BALANCES)
    if lens_dir is not None:
        from ..exchange.lens_folder import check_lens_folder

        check_lens_folder(lens_dir)
    if out is None:
        if lens_dir is None:
            raise InputError("give an output folder (-o DIR) for the sweep")
        out = Path(lens_dir) / "sweep"
    with atomic_folder(out, overwrite=overwrite,
                       inputs=(lens_dir, intensity, disparity)) as tmp:
        design = _load_design(lens_dir, intensity, disparity, example, width, params,
                              cue_kind, stages, sources)
        with stages.stage("sweep"):
            client = scheduler
            if isinstance(scheduler, str):
                from ..simulation.cluster import connect

                client = connect(scheduler)
            try:
                entries, tiles = sweep_table(design, s_vals, w_vals, client=client)
            finally:
                if client is not scheduler:
                    client.close()
        with stages.stage("write"):
            fig, _ = plot_sweep_grid(entries, tiles, s_vals, w_vals)
            (tmp / "sweep.png").write_bytes(plots.fig_to_png(fig, dpi=110))
            ns, nw = len(s_vals), len(w_vals)
            ei = np.array([e["intensity_error"]["mean"] for e in entries]).reshape(nw, ns)
            ed = np.array([e["disparity_error"]["mean"] for e in entries]).reshape(nw, ns)
            fig, _ = plots.plot_sweep_errors(s_vals, w_vals, ei, ed)
            (tmp / "sweep_errors.png").write_bytes(plots.fig_to_png(fig))
            table = {
                "package": {"name": PACKAGE_NAME, "version": __version__},
                "overall_intensities_S": list(s_vals),
                "error_balances_omega_l": list(w_vals),
                "errors": "absolute local errors over active pixels: intensity Eq. 10, "
                          "disparity Eq. 11 relative to max|D|",
                "base_parameters": design.params.to_dict(),
                "runs": entries,
            }
            (tmp / "sweep.json").write_text(json.dumps(table, indent=2) + "\n")
    return Path(out)
