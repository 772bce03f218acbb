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
   * position (Eq. 5): the design aims each prism's mean centre ray at a point
     ``x_aim`` (the pixel centre at first) and takes the prism's offset
     ``Δx = x_aim − x`` from it, in the relaxation and in the geometry, which solves each
     facet's angle for that aim at its real height. The traced lens delivers the centre
     of its red and cyan spots, ``(x̄_red + x̄_cyan)/2``, at ``x_aim + b_x``; the new aim
     is ``x_aim = x_pix − b_x``, so that the delivered centre lands on the pixel centre
     ``x_pix``, where the ideal views of the target hold it. b_x is pooled over the facet
     angle like b (the filters' spread and a wrong index or screen distance act through
     α; a prism's own residual is mostly photon noise and is not fed back); an aim
     stays within one pixel of the pixel centre;

4. **re-runs** the relaxation (:func:`anaglyph_caustics.design.design_from_targets`, or
   the caller's ``redesign``) and the geometry (the caller's ``build_geometry``: the one
   design → geometry path of :mod:`anaglyph_caustics.api`). With a fabrication process
   the outline traced is the as-fabricated one (``traced_outline``:
   :func:`anaglyph_caustics.geometry.as_fabricated` of the built geometry), so what is
   measured and corrected is the lens its tool will cut.

``rounds`` corrections are made, and each corrected lens is traced: round k traces the
lens of k corrections (round 0 the design as given, round ``rounds`` the check of the
last correction). The loop stops early when a round's traced errors (disparity,
intensity, landing position) all improve on the previous round's by less than their
photon noise (twice the standard error of the difference of the two means). Of the
traced lenses the one kept is the one whose views correlate best with the ideal views
of the target (what a viewer sees), among those whose facet-labelled disparity error is
within its photon noise of the smallest, so the lens that comes out is one that has
been traced. The design that comes out has the true targets in ``target_*``, so every
metric compares with what the user asked for.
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
        Most corrections (default 3); each corrected lens is traced, so up to
        ``rounds + 1`` traces in all (the first of the lens as given).
    photons : int
        Photons traced per round (default 20 000 000: on the 200-px demo lens the
        per-prism noise of the mean errors is then well below the corrections).
    seed : int
        Seed of round 0; round k traces with ``seed + k``.
    gain : float
        Fraction of each measured correction applied (default 1: Newton steps; the
        noise shrinkage does the damping).

    Examples
    --------
    >>> from anaglyph_caustics import RefineParameters
    >>> RefineParameters(rounds=2, photons=5_000_000).rounds
    2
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
    from .simulation.tracer import TraceLens, trace

    return trace(TraceLens.from_design(design, geometry)._replace(material=material), sim)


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
    e_photon = meas.label_photon_energy(result)
    m = meas.measure(result.label_moments, screen_distances=result.screen_distances,
                     design_distance=z_h, patch_energy=e_per_area * sp.pixel_size
                     * sp.pixel_height, energy_per_photon=e_photon,
                     overall_intensity=float(design.params.overall_intensity),
                     min_photons=5.0, filter_sample_fraction=ref["filter_sample_fraction"])
    active = np.asarray(design.active, bool)
    rng = float(metrics.get("disparity_range_m") or 0.0) or 1.0
    ok = active & m.valid
    de = (m.disparity - design.target_disparity) / rng
    n_all = np.where(active, m.intensity * e_per_area * sp.pixel_size * sp.pixel_height
                     * float(design.params.overall_intensity) / e_photon, 0.0)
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
           redesign=None, geometry=None, echo=None, traced_outline=None) -> Refinement:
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
    traced_outline : callable, optional
        ``traced_outline(geometry) -> LensGeometry``: the outline that is traced for a
        built geometry, e.g. the as-fabricated one a fabrication process's tool leaves
        (:func:`anaglyph_caustics.geometry.as_fabricated`), so that what is measured and
        corrected is the lens as it will be cut; default: the geometry itself.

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
    aim_x = np.array(np.broadcast_to(np.asarray(truth.aim_x, float), aim_i.shape))
    pitch = float(design.params.setup.pixel_size)
    outline = traced_outline if traced_outline is not None else (lambda g: g)
    cur = design
    geom = geometry if geometry is not None else build_geometry(cur)
    records = []
    traced_lenses = []  # (record, design, geometry, aims) of every traced round
    stopped = f"ran {p.rounds} rounds"
    # round k traces the lens of k corrections; round ``rounds`` traces the last one's
    for k in range(p.rounds + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        sim = sim0.replace(photons=int(p.photons), seed=int(p.seed) + k,
                           screen_distances=(z_h,))
        traced = outline(geom)
        res = _trace(cur, traced, sim, mat)
        t_trace = time.perf_counter() - t0
        summary, m, i_sigma = round_errors(res, cur, traced)
        # where the delivered light lands: the centre of its red and cyan spots against
        # the pixel centre (what the ideal views of the target hold)
        xr, xc = _spot_centroids(res, truth, m)
        ok = active & m.valid
        pos_err = np.where(ok, 0.5 * (xr + xc) - x_pix, np.nan)
        # photon noise of that centre: half the disparity's (the two spots independent)
        pos_sigma = np.where(ok, np.maximum(0.5 * m.disparity_stderr, 1e-4 * pitch), np.nan)
        n_x = int(ok.sum())
        summary["position_error"] = (float(np.mean(np.abs(pos_err[ok]))) / pitch
                                     if n_x else float("nan"))
        summary["position_error_noise"] = (float(np.sqrt(np.sum(pos_sigma[ok] ** 2))) / n_x
                                           / pitch if n_x else float("nan"))
        t_measure = time.perf_counter() - t0 - t_trace
        rec = {
            "round": k,
            "seed": int(p.seed) + k,
            "photons": int(p.photons),
            "outline": "as-designed" if traced is geom else "as-fabricated",
            **{key: summary[key] for key in ("disparity_error", "disparity_error_noise",
                                            "intensity_error", "intensity_error_noise",
                                            "position_error", "position_error_noise",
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
                    "parallax": aim_p.copy(), "landing_x": aim_x.copy()}
        traced_lenses.append((rec, cur, geom, aims_now))
        if k >= 1:
            prev = records[-1]
            gain_d = prev["disparity_error"] - rec["disparity_error"]
            gain_i = prev["intensity_error"] - rec["intensity_error"]
            noise_d = 2 * math.hypot(prev["disparity_error_noise"], rec["disparity_error_noise"])
            noise_i = 2 * math.hypot(prev["intensity_error_noise"], rec["intensity_error_noise"])
            gain_x = prev["position_error"] - rec["position_error"]
            noise_x = 2 * math.hypot(prev["position_error_noise"], rec["position_error_noise"])
            rec["improvement"] = {"disparity": gain_d, "disparity_noise": noise_d,
                                  "intensity": gain_i, "intensity_noise": noise_i,
                                  "position": gain_x, "position_noise": noise_x}
            if not (gain_d > noise_d or gain_i > noise_i or gain_x > noise_x):
                rec["seconds"] = time.perf_counter() - t0
                rec["cpu_seconds"] = time.process_time() - c0
                records.append(rec)
                stopped = f"round {k} improved less than its photon noise"
                if echo:
                    echo(_line(rec))
                break
        if k == p.rounds:  # the last correction's check: no further correction
            rec["seconds"] = time.perf_counter() - t0
            rec["cpu_seconds"] = time.process_time() - c0
            records.append(rec)
            if echo:
                echo(_line(rec))
            break
        # new aims from this round's measurement: the traced lens maps the designed
        # values to the traced ones, I_meas = M I_o and D_meas = s D_o + b (s the round's
        # slope, M and b per prism); the aims are that map inverted at the targets,
        # I_aim = I / M and D_aim = (D - b) / s, so the relaxation's own compromise
        # between intensity and disparity is made afresh for them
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
        # position (Eq. 5): the design aims each prism's mean centre ray at x_aim, the
        # traced spots land at x_aim + b_x; the new aim is x_pix - b_x, so that the
        # delivered centroid lands on the pixel centre. b_x pooled over the facet angle
        # (filters, Fresnel and a wrong index or screen distance act through α); a
        # prism's own residual is not fed back (it is mostly photon noise: fed back, it
        # made the traced landing error larger on the planes example)
        off = np.where(ok, 0.5 * (xr + xc) - np.asarray(cur.aim_x, float), 0.0)
        w_x = np.where(ok, 1.0 / np.where(ok, pos_sigma, 1.0) ** 2, 0.0)
        b_pool = _pooled(alpha, off, w_x, ok)
        b_x = b_pool
        # at most one pixel from the pixel centre: a prism whose light is a pixel off is
        # not chased (its light is lost to a neighbour's shadow, not misaimed)
        new_x = np.clip(x_pix - p.gain * b_x, x_pix - pitch, x_pix + pitch)
        aim_x = np.where(active, new_x, x_pix)
        rec["position_aim_minus_pixel_mean_abs_px"] = float(np.mean(np.abs(
            aim_x[active] - x_pix[active]))) / pitch if active.any() else 0.0
        new = redesign(StoredTargets(aim_i, aim_d, aim_p, dict(truth.disparity_scale),
                                     landing_x=aim_x))
        new = _with_true_targets(new, truth)
        cur = new
        geom = build_geometry(cur)
        rec["seconds"] = time.perf_counter() - t0
        rec["cpu_seconds"] = time.process_time() - c0
        records.append(rec)
        if echo:
            echo(_line(rec))
    kept = _pick([t[0] for t in traced_lenses])
    rec, cur, geom, aims = traced_lenses[kept]
    rec["kept"] = True
    stopped += f"; kept round {kept}"
    return Refinement(design=cur, geometry=geom, rounds=records, aims=aims, stopped=stopped)


def _pick(recs):
    """Index of the traced round to keep.

    What a viewer sees decides: the round whose views correlate best with the ideal views
    of the target (mean of red and cyan), among the rounds whose facet-labelled
    disparity error is within its photon noise (twice the standard error of the
    difference) of the smallest. Without screen metrics, the smallest sum of the mean
    disparity error (of range) and the mean intensity error.
    """
    d_min = min(range(len(recs)), key=lambda i: recs[i]["disparity_error"])

    def near(i):
        a, b = recs[i], recs[d_min]
        return a["disparity_error"] - b["disparity_error"] <= 2 * math.hypot(
            a["disparity_error_noise"], b["disparity_error_noise"])

    def corr(i):
        v = (recs[i].get("screen") or {}).get("view_correlation") or {}
        c = [v.get("red"), v.get("cyan")]
        return float(np.mean(c)) if all(x is not None and np.isfinite(x) for x in c) else None

    ok = [i for i in range(len(recs)) if near(i)]
    if all(corr(i) is not None for i in ok):
        return max(ok, key=corr)
    return min(range(len(recs)), key=lambda i: recs[i]["disparity_error"]
               + recs[i]["intensity_error"])


def _line(rec):
    return (f"refine round {rec['round']}: disparity error {100 * rec['disparity_error']:.3f} "
            f"± {100 * rec['disparity_error_noise']:.3f} % of range, intensity error "
            f"{rec['intensity_error']:.4f} ± {rec['intensity_error_noise']:.4f}, position "
            f"error {rec['position_error']:.4f} ± {rec['position_error_noise']:.4f} px, "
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

    Three panels: the disparity errors (facet-labelled and screen), the intensity error,
    and the landing error of the spots' centre with the views' correlation beside it.

    Parameters
    ----------
    rounds : list of dict
        :attr:`Refinement.rounds`.
    path : str or Path
    """
    from matplotlib.figure import Figure

    k = [r["round"] for r in rounds]
    fig = Figure(figsize=(10, 3.6), dpi=100)
    ax1, ax2, ax3 = fig.subplots(1, 3)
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
    xx = [r.get("position_error", float("nan")) for r in rounds]
    xn = [2 * r.get("position_error_noise", float("nan")) for r in rounds]
    ax3.errorbar(k, xx, yerr=xn, marker="o", color="k", label="landing error")
    ax3.set_xlabel("round")
    ax3.set_ylabel("mean |landing error|, pixels")
    vc = [(r.get("screen") or {}).get("view_correlation") or {} for r in rounds]
    ax3b = ax3.twinx()
    for name, colour in (("red", "tab:red"), ("cyan", "tab:cyan")):
        ax3b.plot(k, [v.get(name, float("nan")) for v in vc], marker="s", ls="--",
                  color=colour, label=f"{name} view correlation")
    ax3b.set_ylabel("view correlation with the ideal view")
    h1, l1 = ax3.get_legend_handles_labels()
    h2, l2 = ax3b.get_legend_handles_labels()
    ax3b.legend(h1 + h2, l1 + l2, fontsize=7, loc="best")
    kept = [r["round"] for r in rounds if r.get("kept")]
    for ax in (ax1, ax2, ax3):
        for kk in kept:  # the traced lens that was kept
            ax.axvline(kk, color="0.6", ls=":", lw=1)
        ax.set_xticks(k)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, format="png", metadata={"Software": None})
