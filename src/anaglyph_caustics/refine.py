"""Traced refinement: correct the design against its own photon-traced caustic.

The design (Eqs. 1-8, Algorithm A1) predicts each prism's light from a model: one
wavelength per filter, Fresnel transmission at the mean wavelength, the facet's centre
height, no stray light. The tracer is exact, so a lens can be designed, traced, and
designed again for *aims* that compensate what the model leaves out: the spread of
each filter's wavelengths, Fresnel and ghost light, curved facets and their heights,
or a material whose real index is not the one the design assumed.

Each round:

1. **traces** the lens (its geometry from the caller's builder), on the design screen
   only, with seed ``seed + round``;
2. **measures** each prism's delivered energy and its red and cyan spot centroids
   behind the real filters (:func:`anaglyph_caustics.simulation.measure.measure`, the
   facet-labelled moments), with their photon noise;
3. **corrects the aims** the design works towards, each correction shrunk by the factor
   ``max(0, 1 − σ²/e²)`` of its photon noise σ (positive-part James-Stein), so that
   photon noise is not fed back:

   the traced lens maps each prism's designed values (I_o, D_o) to the traced ones,
   ``I_meas = M I_o`` and ``D_meas = s D_o + b`` (s the round's traced over designed
   disparity slope, M and b per prism); the aims are this map inverted at the targets:

   * intensity (the width, Eq. 7): ``I_aim = I / M`` (M within [1/4, 4]); where that
     passes 1 somewhere (a prism cannot deliver more than S allows) all aims are
     scaled down together, so the image keeps its shape;
   * disparity (α, Eqs. 1-4): ``D_aim = (D − b) / s``, held within the reach of the
     largest angle (in ``parallax`` mode the parallax aim is left, the disparity there
     being a by-product).

   M and b are estimated by pooling the prisms in 24 bins of the facet angle α (the
   model's misses, filters, Fresnel, stray light, depend smoothly on α, a prism's photon
   noise does not); M also takes each prism's own residual, shrunk by its Poisson
   noise. The map is the *model's* error (traced against designed), not the error
   against the target: the relaxation's compromise between intensity and disparity
   (Eqs. 10-11) depends on the aims and is made afresh each round;
   * position: the measured centre of the two spots ``(x̄_red + x̄_cyan)/2`` against the
     pixel's centre is measured and recorded (``position_error_mean_abs_m``), not
     corrected: the geometry stage solves each facet's angle so that its light lands on
     its pixel's centre from wherever the facet lies, so moving a prism does not move
     its light; a correction needs a per-prism aim point, which the design does not
     hold;

4. **re-runs** the relaxation (:func:`anaglyph_caustics.design.design_from_targets`, or
   the caller's ``redesign``) and the geometry (the caller's ``build_geometry``: the one
   design → geometry path of :mod:`anaglyph_caustics.api`, so a fabrication process that
   builds an as-fabricated outline is what gets traced and refined).

The loop stops early when a round's traced errors improve on the previous round's by
less than their photon noise (twice the standard error of the difference of the two
means), and keeps the better of the two lenses (by the sum of the two mean errors). The
design that comes out has the true targets in ``target_*``, so every metric compares
with what the user asked for.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .design import StoredTargets, design_from_targets, disparity_error_reference
from .errors import InputError

__all__ = ["RefineParameters", "Refinement", "refine", "round_errors", "error_figure"]


@dataclasses.dataclass(frozen=True)
class RefineParameters:
    """How the traced refinement runs.

    Parameters
    ----------
    rounds : int
        Most rounds (each one trace and one redesign; default 3).
    photons : int
        Photons traced per round (default 20 000 000: on the 200-px demo lens the
        per-prism noise of the mean errors is then well below the corrections).
    seed : int
        Seed of round 0; round k traces with ``seed + k``.
    gain : float
        Fraction of each measured correction applied (default 1: Newton steps; the
        noise shrinkage does the damping).
    """

    rounds: int = 3
    photons: int = 20_000_000
    seed: int = 0
    gain: float = 1.0

    def __post_init__(self):
        for name in ("rounds", "photons", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (
                    0 if name == "seed" else 1):
                raise InputError(f"refinement {name} must be a positive integer, got {v!r}")
        if not (isinstance(self.gain, (int, float)) and 0 < self.gain <= 1.5):
            raise InputError(f"refinement gain must lie in (0, 1.5], got {self.gain!r}")

    def to_dict(self) -> dict:
        """JSON-ready description."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Refinement:
    """The outcome of :func:`refine`.

    Attributes
    ----------
    design : LensDesign
        The refined design (true targets in ``target_*``).
    geometry : LensGeometry
        Its geometry, from the caller's builder.
    rounds : list of dict
        One record per traced round (errors, noise, corrections, seed, seconds).
    aims : dict of ndarray of shape (H, W)
        The aims the final design was relaxed for: ``intensity``, ``disparity``,
        ``parallax``.
    stopped : str
        Why the loop ended.
    """

    design: object
    geometry: object
    rounds: list
    aims: dict
    stopped: str


def _trace(design, geometry, sim, material):
    from .simulation.tracer import trace

    sp = design.params.setup
    return trace(geometry, sim, material=material, pixel_x=design.pixel_x,
                 pixel_y=design.pixel_y, pixel_size=sp.pixel_size,
                 pixel_height=sp.pixel_height, screen_distance=float(design.screen_distance))


def round_errors(result, design, geometry) -> tuple:
    """Traced errors of one round against the true targets, and their photon noise.

    Parameters
    ----------
    result : TraceResult
    design : LensDesign
        With the true targets.
    geometry : LensGeometry

    Returns
    -------
    summary : dict
        ``disparity_error`` and ``intensity_error``: mean |error| (fraction of the range,
        units of I) over the lit prisms measured; ``..._noise``: the standard error of
        those means from photon noise; ``valid_fraction``; the full ``metrics`` of
        :func:`anaglyph_caustics.simulation.run.analyse` (screen metrics included).
    measurement : Measurement
    """
    from .simulation import measure as meas
    from .simulation import run

    images, arrays, metrics = run.analyse(result, design, geometry)
    sp = design.params.setup
    z_h = float(design.screen_distance)
    e_per_area = float(result.emitted) * float(result.energy_per_photon) / run._emission_area(
        result, geometry)
    ref = run.sun_reference(result.params,
                            wavelength_grid=getattr(result, "wavelength_grid", None),
                            channels=getattr(result, "channels", None),
                            names=getattr(result, "channel_names", None))
    m = meas.measure(result.label_moments, screen_distances=result.screen_distances,
                     design_distance=z_h, patch_energy=e_per_area * sp.pixel_size
                     * sp.pixel_height, energy_per_photon=float(result.energy_per_photon),
                     overall_intensity=float(design.params.overall_intensity),
                     min_photons=5.0, filter_sample_fraction=ref["filter_sample_fraction"])
    active = np.asarray(design.active, bool)
    rng = float(metrics.get("disparity_range_m") or 0.0) or 1.0
    ok = active & m.valid
    de = (m.disparity - design.target_disparity) / rng
    n_all = np.where(active, m.intensity * e_per_area * sp.pixel_size * sp.pixel_height
                     * float(design.params.overall_intensity)
                     / float(result.energy_per_photon), 0.0)
    i_sigma = np.where(n_all > 0, m.intensity / np.sqrt(np.maximum(n_all, 1.0)), 0.0)
    ie = m.intensity - design.target_intensity
    n_d, n_i = int(ok.sum()), int(active.sum())
    summary = {
        "disparity_error": float(np.mean(np.abs(de[ok]))) if n_d else float("nan"),
        "disparity_error_noise": float(np.sqrt(np.sum((m.disparity_stderr[ok] / rng) ** 2))
                                       / n_d) if n_d else float("nan"),
        "intensity_error": float(np.mean(np.abs(ie[active]))) if n_i else float("nan"),
        "intensity_error_noise": float(np.sqrt(np.sum(i_sigma[active] ** 2)) / n_i)
        if n_i else float("nan"),
        "valid_fraction": n_d / n_i if n_i else float("nan"),
        "disparity_measured_vs_target_slope": _slope(design.target_disparity[ok],
                                                     m.disparity[ok]),
        "metrics": metrics,
    }
    return summary, m, i_sigma


#: Bins of the facet angle over which the model's errors are pooled.
POOL_BINS = 24


def _pooled(alpha, value, weight, mask, bins=POOL_BINS):
    """Weighted mean of ``value`` in quantile bins of ``alpha``, interpolated per prism.

    What the design's model misses (the filters' spread of indices, Fresnel transmission,
    stray light) depends smoothly on the facet angle, while one prism's photon noise does
    not: pooled over the prisms of similar angle, the model's error is measured with the
    noise of hundreds of prisms instead of one.

    Returns
    -------
    ndarray of shape (H, W)
        The pooled value at every prism's angle (0 where ``alpha`` is not finite, or
        where fewer than two bins hold data).
    """
    sel = np.asarray(mask, bool) & np.isfinite(alpha) & (np.asarray(weight) > 0) \
        & np.isfinite(value)
    out = np.zeros(np.shape(alpha))
    if sel.sum() < 2 * bins:
        return out
    a, v, w = alpha[sel], value[sel], weight[sel]
    edges = np.quantile(a, np.linspace(0, 1, bins + 1))
    k = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, bins - 1)
    sw = np.bincount(k, w, bins)
    good = sw > 0
    if good.sum() < 2:
        return out
    centre = np.bincount(k, w * a, bins)[good] / sw[good]
    mean = np.bincount(k, w * v, bins)[good] / sw[good]
    fin = np.isfinite(alpha)
    out[fin] = np.interp(alpha[fin], centre, mean)
    return out


def _slope(x, y):
    """Least-squares slope of y against x through the origin (NaN if undefined)."""
    den = float(np.sum(np.asarray(x) ** 2))
    return float(np.sum(np.asarray(x) * np.asarray(y)) / den) if den > 0 else float("nan")


def _shrink(err, sigma):
    """Noise shrinkage factor ``max(0, 1 − σ²/e²)`` of a measured error e of noise σ.

    The positive-part James-Stein factor: a measured error is the true one plus noise,
    ``E[e²] = e_true² + σ²``, so ``1 − σ²/e²`` estimates ``e_true²/(e_true² + σ²)``, the
    factor that minimises the expected squared error after the correction. An error no
    larger than its noise is not corrected at all.
    """
    e2 = np.asarray(err, float) ** 2
    s2 = np.asarray(sigma, float) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(e2 > 0, 1.0 - s2 / np.where(e2 > 0, e2, 1.0), 0.0)
    return np.clip(np.where(np.isfinite(f), f, 0.0), 0.0, 1.0)


def _with_true_targets(new, truth):
    """Relabel ``new`` (relaxed for aims) with the true targets and its errors against them."""
    active = np.asarray(truth.active, bool)
    inten = np.asarray(truth.target_intensity, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_i = np.where(active, 1.0 - new.designed_intensity / np.where(active, inten, 1.0), 0.0)
    q, target, scale = disparity_error_reference(truth)
    designed = new.designed_parallax if q == "parallax" else new.designed_disparity
    e_d = np.where(active, (designed - target) / scale, 0.0)
    return dataclasses.replace(
        new, target_intensity=truth.target_intensity, target_disparity=truth.target_disparity,
        target_parallax=truth.target_parallax, intensity_error=e_i, disparity_error=e_d,
        disparity_scale=dict(truth.disparity_scale),
    )


def refine(design, *, build_geometry, params=None, simulation=None, material=None,
           redesign=None, geometry=None, echo=None) -> Refinement:
    """Refine a design against its traced caustic (see the module notes).

    Parameters
    ----------
    design : LensDesign
        The design to refine (its ``target_*`` are the true targets).
    build_geometry : callable
        ``build_geometry(design) -> LensGeometry``: the lens's one design → geometry path
        (with its profile, alignment and any fabrication process).
    params : RefineParameters, optional
    simulation : SimulationParameters, optional
        Sun, spectrum, filters, side faces of the traces; ``photons``, ``seed`` and the
        screens are set per round from ``params``.
    material : Material, optional
        What the lens is really made of (default the design's material).
    redesign : callable, optional
        ``redesign(targets) -> LensDesign`` for a ``StoredTargets``; default
        :func:`~anaglyph_caustics.design.design_from_targets` with the design's parameters.
    geometry : LensGeometry, optional
        The design's geometry if already built.
    echo : callable, optional
        Called with one line per round.

    Returns
    -------
    Refinement
    """
    from .simulation import SimulationParameters

    p = params if params is not None else RefineParameters()
    if not isinstance(p, RefineParameters):
        raise InputError(f"params must be RefineParameters, got {type(p).__name__}")
    sim0 = simulation if simulation is not None else SimulationParameters()
    mat = material if material is not None else design.params.material
    z_h = float(design.screen_distance)
    if redesign is None:
        def redesign(targets):
            return design_from_targets(targets, design.params)

    truth = design
    active = np.asarray(truth.active, bool)
    aim_i = np.array(truth.target_intensity, dtype=float)
    aim_d = np.array(truth.target_disparity, dtype=float)
    aim_p = np.array(truth.target_parallax, dtype=float)
    x_pix = np.broadcast_to(np.asarray(truth.pixel_x, float), aim_i.shape)
    from ._kernels import prism as _kp

    n_c, n_r, _ = design.params.indices
    reach = (1.0 - 1e-6) * _kp.disparity_mag(design.params.max_angle, 0.0, z_h, n_c, n_r)
    cur = design
    geom = geometry if geometry is not None else build_geometry(cur)
    records = []
    best = None  # (score tuple, design, geometry, aims)
    stopped = f"ran {p.rounds} rounds"
    for k in range(p.rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        sim = sim0.replace(photons=int(p.photons), seed=int(p.seed) + k,
                           screen_distances=(z_h,))
        res = _trace(cur, geom, sim, mat)
        t_trace = time.perf_counter() - t0
        summary, m, i_sigma = round_errors(res, cur, geom)
        t_measure = time.perf_counter() - t0 - t_trace
        rec = {
            "round": k,
            "seed": int(p.seed) + k,
            "photons": int(p.photons),
            **{key: summary[key] for key in ("disparity_error", "disparity_error_noise",
                                            "intensity_error", "intensity_error_noise",
                                            "valid_fraction",
                                            "disparity_measured_vs_target_slope")},
            "screen": summary["metrics"].get("screen"),
            "disparity_measured_vs_designed_slope":
                summary["metrics"].get("disparity_measured_vs_designed_slope"),
            "intensity_correlation_target":
                summary["metrics"].get("intensity_correlation_target"),
            "trace_seconds": t_trace,
            "measure_seconds": t_measure,
        }
        aims_now = {"intensity": aim_i.copy(), "disparity": aim_d.copy(),
                    "parallax": aim_p.copy()}
        if best is None or _score(rec) < _score(best[0]):
            best = (rec, cur, geom, aims_now)
        if k >= 1:
            prev = records[-1]
            gain_d = prev["disparity_error"] - rec["disparity_error"]
            gain_i = prev["intensity_error"] - rec["intensity_error"]
            noise_d = 2 * math.hypot(prev["disparity_error_noise"], rec["disparity_error_noise"])
            noise_i = 2 * math.hypot(prev["intensity_error_noise"], rec["intensity_error_noise"])
            rec["improvement"] = {"disparity": gain_d, "disparity_noise": noise_d,
                                  "intensity": gain_i, "intensity_noise": noise_i}
            if not (gain_d > noise_d or gain_i > noise_i):
                rec["seconds"] = time.perf_counter() - t0
                rec["cpu_seconds"] = time.process_time() - c0
                records.append(rec)
                stopped = (f"round {k} improved less than its photon noise; kept round "
                           f"{best[0]['round']}")
                if echo:
                    echo(_line(rec))
                break
        # new aims from this round's measurement: the traced lens maps the designed
        # values to the traced ones, I_meas = M I_o and D_meas = s D_o + b (s the round's
        # slope, M and b per prism); the aims are that map inverted at the targets,
        # I_aim = I / M and D_aim = (D - b) / s, so the relaxation's own compromise
        # between intensity and disparity is made afresh for them
        ok = active & m.valid
        i_o = np.asarray(cur.designed_intensity, float)
        lit = active & (m.intensity > 0) & (i_o > 0)
        # photon noise of the larger of the traced and the designed energy
        sigma = i_sigma * np.sqrt(np.where(lit, np.maximum(i_o / np.where(
            lit, m.intensity, 1.0), 1.0), 1.0))
        # at most a factor 4 either way: a prism that delivers far less than designed
        # (shadowed, or its light reflected back) is not made huge
        m_ratio = np.clip(np.where(lit, m.intensity / np.where(lit, i_o, 1.0), 1.0), 0.25, 4.0)
        alpha = np.asarray(cur.alpha, float)
        w_i = np.where(lit, (i_o / np.where(sigma > 0, sigma, np.inf)) ** 2, 0.0)
        m_pool = 1.0 + _pooled(alpha, m_ratio - 1.0, w_i, lit)
        f_i = _shrink(np.where(lit, m.intensity - m_pool * i_o, 0.0), sigma)
        m_eff = m_pool + f_i * (m_ratio - m_pool)
        m_eff = 1.0 + p.gain * (m_eff - 1.0)
        aim_i = np.where(active, truth.target_intensity / m_eff, aim_i)
        # no prism can deliver more than S allows: where the aims would pass 1, all are
        # scaled down together (the image keeps its shape; a uniform loss stays), by
        # their 99.9th percentile so that one noisy prism does not dim the lens
        top = float(np.percentile(aim_i[active], 99.9)) if active.any() else 1.0
        if top > 1.0:
            aim_i = aim_i / top
        aim_i = np.where(active, np.clip(aim_i, 1e-6, 1.0), aim_i)
        d_o = np.asarray(cur.designed_disparity, float)
        slope = rec["disparity_measured_vs_designed_slope"]
        slope = float(np.clip(slope, 0.5, 2.0)) if slope and np.isfinite(slope) else 1.0
        rec["correction_slope"] = slope
        b_d = np.where(ok, m.disparity - slope * d_o, 0.0)
        w_d = np.where(ok, 1.0 / np.where(ok, m.disparity_stderr, 1.0) ** 2, 0.0)
        # pooled only: a prism's own disparity residual is not fed back, because its
        # standard error comes from the sample variance of a few filtered photons and is
        # itself too noisy for the shrinkage to be trusted
        b_d = np.where(active, _pooled(alpha, b_d, w_d, ok), 0.0)
        if truth.params.mode != "parallax":
            # an aim beyond what the largest angle reaches cannot be designed: hold it
            # at the larger of the target and the reach of the narrowest facet
            lim = np.maximum(reach, np.abs(truth.target_disparity))
            new_d = (truth.target_disparity - p.gain * b_d) / slope
            aim_d = np.where(active, np.clip(new_d, -lim, lim), aim_d)
        rec["intensity_aim_over_target_mean"] = float(np.mean(
            aim_i[active] / truth.target_intensity[active]))
        rec["disparity_aim_minus_target_mean_abs_m"] = float(np.mean(np.abs(
            aim_d[active] - truth.target_disparity[active])))
        xr, xc = _spot_centroids(res, truth, m)
        pos = np.where(ok, 0.5 * (xr + xc) - x_pix, np.nan)
        rec["position_error_mean_abs_m"] = float(np.nanmean(np.abs(pos))) if ok.any() else None
        new = redesign(StoredTargets(aim_i, aim_d, aim_p, dict(truth.disparity_scale)))
        new = _with_true_targets(new, truth)
        cur = new
        geom = build_geometry(cur)
        rec["seconds"] = time.perf_counter() - t0
        rec["cpu_seconds"] = time.process_time() - c0
        records.append(rec)
        if echo:
            echo(_line(rec))
    else:
        # the last correction has not been traced: keep it (every round so far improved)
        best = None
    aims = {"intensity": aim_i, "disparity": aim_d, "parallax": aim_p}
    if best is not None:
        _, cur, geom, aims = best
    return Refinement(design=cur, geometry=geom, rounds=records, aims=aims, stopped=stopped)


def _score(rec):
    """One figure to rank rounds: mean |disparity error| (of range) + mean |intensity error|."""
    return rec["disparity_error"] + rec["intensity_error"]


def _line(rec):
    return (f"refine round {rec['round']}: disparity error {100 * rec['disparity_error']:.3f} "
            f"± {100 * rec['disparity_error_noise']:.3f} % of range, intensity error "
            f"{rec['intensity_error']:.4f} ± {rec['intensity_error_noise']:.4f}, "
            f"{rec.get('seconds', 0.0):.1f} s")


def _spot_centroids(result, design, m):
    """Red and cyan x-centroids (H, W) of each facet's light on the design screen, metres."""
    from .simulation import measure as meas

    md = np.asarray(result.label_moments, float)[m.design_screen]
    out = []
    for k in (meas.WEIGHT_RED, meas.WEIGHT_CYAN):
        sw = md[..., k, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            out.append(np.where(sw > 0, md[..., k, 1] / np.where(sw > 0, sw, 1.0), np.nan))
    return out[0], out[1]


def error_figure(rounds, path):
    """Plot the traced errors against the round (PNG), with their photon noise.

    Parameters
    ----------
    rounds : list of dict
        :attr:`Refinement.rounds`.
    path : str or Path
    """
    from matplotlib.figure import Figure

    k = [r["round"] for r in rounds]
    fig = Figure(figsize=(7, 3.6), dpi=100)
    ax1, ax2 = fig.subplots(1, 2)
    d = [100 * r["disparity_error"] for r in rounds]
    dn = [200 * r["disparity_error_noise"] for r in rounds]
    ax1.errorbar(k, d, yerr=dn, marker="o", label="facet-labelled")
    sd = [100 * ((r.get("screen") or {}).get("disparity_error_fraction_of_range") or {})
          .get("mean", float("nan")) for r in rounds]
    ax1.plot(k, sd, marker="s", label="screen (stereo matcher)")
    ax1.set_xlabel("round")
    ax1.set_ylabel("mean |disparity error|, % of range")
    ax1.legend(fontsize=8)
    ii = [r["intensity_error"] for r in rounds]
    inn = [2 * r["intensity_error_noise"] for r in rounds]
    ax2.errorbar(k, ii, yerr=inn, marker="o", color="C2")
    ax2.set_xlabel("round")
    ax2.set_ylabel("mean |intensity error| (units of I)")
    for ax in (ax1, ax2):
        ax.set_xticks(k)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None})
