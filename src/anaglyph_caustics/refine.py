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
   facet-labelled moments), with their photon noise, and each prism's light on the
   screen where its target puts it (:func:`screen_light`);
3. **corrects the aims** the design works towards, each correction shrunk by the factor
   ``max(0, 1 − σ²/e²)`` of its photon noise σ (positive-part James-Stein), so that
   photon noise is not fed back:

   * intensity (the width, Eq. 7), from what a viewer sees once the light lands on its
     pixels (the spots' mean landing error within :data:`LANDING_TOLERANCE`; before
     that the views, read where the target puts the light, would show a neighbour's
     light, and the aims come from each prism's facet-labelled energy instead,
     :func:`facet_aims`): the traced views on the
     design screen (units of the direct sun behind each filter) against the ideal views
     of the target that the screen metrics compare them with
     (:func:`anaglyph_caustics.simulation.screen.ideal_views`), both smoothed as the
     metrics smooth them. Each filter's traced view T is fitted by ``a V + c`` of its
     ideal view V over the image area (least squares); the views' Pearson correlation
     is blind to a and c (a uniform loss, a uniform background of ghost light), and no
     prism's width can take a uniform background away, so the traced light is taken
     relative to the fit, ``(T − c) / a``. Pixel (r, c)'s light is read where the target
     puts it, the red view at ``x − D/2`` and the cyan view at ``x + D/2`` on its row's
     centre line, the two filters added: ``L_traced`` and ``L_ideal``. What lands there
     holds the prism's own light and what else the lens puts there: Fresnel ghosts,
     the neighbours' spill, the sun's blur. The aim is divided by their ratio,
     ``I_aim ← I_aim / M`` with ``M = L_traced / L_ideal`` (within [1/4, 4]): the
     correction accumulates over the rounds (the relaxation's compromise between
     intensity and disparity, Eqs. 10-11, is part of what the screen shows and is
     corrected with the rest). M is pooled over 24 bins of the facet angle α and each
     prism's own residual ``L_traced − M_pool L_ideal`` shrunk by its photon noise (the
     bins' Poisson variance carried through the smoothing). The correction moves light
     between the prisms and keeps the aims' sum; the sum is set by the facet-labelled
     energy (a uniform loss, Fresnel's or the filters', which the views' correlation
     does not see): multiplied by the targets' energy over the delivered one, but raised
     only as far as the aims have room below 1 (their 99.9th percentile reaching it),
     so that few prisms are held at 1 and the image keeps its shape (a uniform loss
     stays). An aim that passes 1 (a prism cannot deliver more than S allows) is held
     at 1;
   * disparity (α, Eqs. 1-4): the traced lens maps each prism's designed disparity
     ``D_o`` to the traced one, ``D_meas = s D_o + b`` (s the round's traced over
     designed disparity slope, b per prism); the aim is this map inverted at the
     target, ``D_aim = (D − b) / s``, held within the reach of the largest angle (in
     ``parallax`` mode the parallax aim is left, the disparity there being a
     by-product). b is estimated by pooling the prisms in 24 bins of α (the model's
     misses, filters, Fresnel, stray light, depend smoothly on α, a prism's photon
     noise does not). The map is the *model's* error (traced against designed), not the
     error against the target: the relaxation's compromise between intensity and
     disparity depends on the aims and is made afresh each round;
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
intensity, landing position) and its views' correlation with the ideal views all improve
on the previous round's by less than their photon noise (twice the standard error of
the difference; the correlation's to first order in the bins' Poisson noise). Of the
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

__all__ = ["RefineParameters", "Refinement", "refine", "round_errors", "screen_light",
           "screen_aims", "facet_aims", "LANDING_TOLERANCE", "error_figure"]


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
    intensity_sigma : ndarray of shape (H, W)
        Photon noise of each prism's facet-labelled intensity.
    views : dict
        The traced and ideal views of the design screen and the variance of a bin
        (:func:`_traced_views`), for :func:`screen_light`.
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
    return summary, m, i_sigma, _traced_views(result, metrics, arrays, e_per_area, ref,
                                              e_photon)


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
        summary, m, i_sigma, views = round_errors(res, cur, traced)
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
        # each prism's light where it lands in the views, and the views' correlation
        # noise (for the stopping rule)
        sl = screen_light(views["red"], views["cyan"], cur, tuple(res.extent),
                          sun_diameter=float(res.params.sun_diameter),
                          unit_red=views["unit_red"], unit_cyan=views["unit_cyan"],
                          ideal=views["ideal"])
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
            "view_correlation_noise": dict(sl["correlation_noise"]),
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
            gain_v = _view_corr(rec) - _view_corr(prev)
            noise_v = 2 * math.hypot(_view_corr_noise(prev), _view_corr_noise(rec))
            rec["improvement"] = {"disparity": gain_d, "disparity_noise": noise_d,
                                  "intensity": gain_i, "intensity_noise": noise_i,
                                  "position": gain_x, "position_noise": noise_x,
                                  "view_correlation": gain_v,
                                  "view_correlation_noise": noise_v}
            if not (gain_d > noise_d or gain_i > noise_i or gain_x > noise_x
                    or gain_v > noise_v):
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
        alpha = np.asarray(cur.alpha, float)
        if not rec["position_error"] <= LANDING_TOLERANCE:
            # the light does not land where the target puts it yet: the screen, read
            # there, would see a neighbour's light; the facet-labelled energy instead
            aim_i = facet_aims(aim_i, truth.target_intensity, cur.designed_intensity,
                               m.intensity, i_sigma, alpha, active, gain=p.gain)
            rec["intensity_correction"] = "facet"
        else:
            # from the screen (what a viewer sees), see screen_aims and the module notes
            lit = active & (np.asarray(cur.designed_intensity, float) > 0)
            # the level: the facet-labelled energy delivered against the targets' (a
            # uniform loss, which the views do not show), fed back on the aims' sum
            lit_f = active & (m.intensity > 0)
            e_meas = float(np.sum(m.intensity[lit_f]))
            level = (float(np.sum(truth.target_intensity[lit_f])) / e_meas
                     if e_meas > 0 else 1.0)
            level = 1.0 + p.gain * (float(np.clip(level, 0.5, 2.0)) - 1.0)
            aim_i, _ = screen_aims(aim_i, sl, alpha, lit, gain=p.gain, level=level)
            rec["intensity_correction"] = "screen"
            rec["intensity_level"] = level
            rec["screen_fit"] = {"slope": sl["slope"], "offset": sl["offset"]}
        rec["intensity_aims_at_1_fraction"] = float(np.mean(aim_i[active] >= 1.0)) \
            if active.any() else 0.0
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
        c = _view_corr(recs[i])
        return c if np.isfinite(c) else None

    ok = [i for i in range(len(recs)) if near(i)]
    if all(corr(i) is not None for i in ok):
        return max(ok, key=corr)
    return min(range(len(recs)), key=lambda i: recs[i]["disparity_error"]
               + recs[i]["intensity_error"])


def _view_corr(rec):
    """Mean of a round's red and cyan view correlations (NaN without screen metrics)."""
    v = (rec.get("screen") or {}).get("view_correlation") or {}
    c = [v.get("red"), v.get("cyan")]
    return float(np.mean(c)) if all(x is not None for x in c) else float("nan")


def _view_corr_noise(rec):
    """Photon noise of :func:`_view_corr` (the two filters' noise taken as independent)."""
    n = rec.get("view_correlation_noise") or {}
    return 0.5 * math.hypot(float(n.get("red", 0.0)), float(n.get("cyan", 0.0)))


def _line(rec):
    return (f"refine round {rec['round']}: disparity error {100 * rec['disparity_error']:.3f} "
            f"± {100 * rec['disparity_error_noise']:.3f} % of range, intensity error "
            f"{rec['intensity_error']:.4f} ± {rec['intensity_error_noise']:.4f}, position "
            f"error {rec['position_error']:.4f} ± {rec['position_error_noise']:.4f} px, "
            f"{rec.get('seconds', 0.0):.1f} s")


#: Mean landing error of the spots' centre, in pixels, up to which a round corrects the
#: intensity aims from the screen views: they are read where the target puts each
#: pixel's light, which holds the prism's own spot only once its light lands there.
LANDING_TOLERANCE = 0.25


def _noise_of_larger(sigma, measured, reference, lit):
    """Scale the photon noise ``sigma`` of ``measured`` to the larger of it and ``reference``."""
    return sigma * np.sqrt(np.where(lit, np.maximum(
        reference / np.where(lit, measured, 1.0), 1.0), 1.0))


def _model_ratio(measured, reference, sigma, weight, alpha, lit, gain):
    """Return the correction factor M of measured over reference light, per prism.

    The ratio (at most a factor 4 either way: a prism whose light is mostly elsewhere,
    shadowed or reflected back, is not made huge) is pooled over the facet angle with
    ``weight`` (:func:`_pooled`), and each prism's own residual from the pool is shrunk by
    its photon noise ``sigma`` (:func:`_shrink`); ``gain`` of the correction is applied.
    """
    ratio = np.clip(np.where(lit, measured / np.where(lit, reference, 1.0), 1.0), 0.25, 4.0)
    m_pool = 1.0 + _pooled(alpha, ratio - 1.0, weight, lit)
    f = _shrink(np.where(lit, measured - m_pool * reference, 0.0), sigma)
    return 1.0 + gain * (m_pool + f * (ratio - m_pool) - 1.0)


def facet_aims(aim, target, designed, delivered, sigma, alpha, active, *, gain=1.0):
    """Intensity aims from each prism's facet-labelled energy (the model's error).

    The traced lens maps each prism's designed intensity I_o to the delivered one,
    ``I_meas = M I_o``; the aim is that map inverted at the target, ``I / M``, with M
    within [1/4, 4], pooled over the facet angle (:func:`_pooled`) and each prism's own
    residual shrunk by its photon noise (:func:`_shrink`). Where the aims would pass 1
    (a prism cannot deliver more than S allows) all are scaled down together by their
    99.9th percentile, so that the image keeps its shape.

    Parameters
    ----------
    aim : ndarray of shape (H, W)
        The aims the traced lens was relaxed for (kept at inactive pixels).
    target, designed, delivered : ndarray of shape (H, W)
        Target, designed and traced (facet-labelled) intensity.
    sigma : ndarray of shape (H, W)
        Photon noise of ``delivered``.
    alpha : ndarray of shape (H, W)
        Facet angles, radians.
    active : ndarray of shape (H, W), bool
    gain : float
        Fraction of the correction applied.

    Returns
    -------
    ndarray of shape (H, W)
        The new aims, within [1e-6, 1] at the active pixels.
    """
    i_o = np.asarray(designed, float)
    delivered = np.asarray(delivered, float)
    lit = active & (delivered > 0) & (i_o > 0)
    sig = _noise_of_larger(sigma, delivered, i_o, lit)
    w = np.where(lit, (i_o / np.where(sig > 0, sig, np.inf)) ** 2, 0.0)
    m_eff = _model_ratio(delivered, i_o, sig, w, alpha, lit, gain)
    new = np.where(active, np.asarray(target, float) / m_eff, aim)
    top = float(np.percentile(new[active], 99.9)) if active.any() else 1.0
    if top > 1.0:
        new = new / top
    return np.where(active, np.clip(new, 1e-6, 1.0), new)


def screen_aims(aim, light, alpha, lit, *, gain=1.0, level=1.0) -> tuple:
    """Intensity aims corrected by the light each prism puts where its target asks for it.

    Parameters
    ----------
    aim : ndarray of shape (H, W)
        The intensity aims the traced lens was relaxed for.
    light : dict
        :func:`screen_light` of the traced lens's views.
    alpha : ndarray of shape (H, W)
        The traced lens's facet angles, radians (for the pooling).
    lit : ndarray of shape (H, W), bool
        The prisms that were designed to deliver light.
    gain : float
        Fraction of the correction applied.
    level : float
        Factor on the aims' sum (the targets' energy over the delivered one).

    Returns
    -------
    aim : ndarray of shape (H, W)
        ``κ aim / M`` within [1e-6, 1] at the lit prisms whose light was read, the given
        aim elsewhere; ``M = traced / ideal`` (:func:`screen_light`'s, relative to the
        fit), within [1/4, 4], pooled over the facet angle (:func:`_pooled`) and each
        prism's own residual shrunk by its photon noise (:func:`_shrink`); κ keeps the
        aims' sum over the lit prisms, times ``level`` (where ``level`` > 1, only as far
        as the 99.9th percentile of the aims stays within 1).
    m : ndarray of shape (H, W)
        The M applied (1 where none was).
    """
    t, v = light["traced"], light["ideal"]
    lit = np.asarray(lit, bool) & (t > 0) & (v > 0)
    sigma = _noise_of_larger(light["sigma"], t, v, lit)
    w = np.where(lit, v ** 2 / np.maximum(sigma, 1e-12) ** 2, 0.0)
    m = np.where(lit, _model_ratio(t, v, sigma, w, alpha, lit, gain), 1.0)
    new = np.where(lit, aim / m, aim)
    if lit.any() and np.sum(new[lit]) > 0:
        # the correction moves light between the prisms, the aims' sum kept; the sum is
        # then raised by ``level`` only as far as the aims have room below 1 (their
        # 99.9th percentile reaching it), so that the prisms held at 1 stay few
        new = np.where(lit, new * (float(np.sum(aim[lit])) / float(np.sum(new[lit]))), aim)
        if level > 1.0:
            level = min(level, max(1.0, 1.0 / float(np.percentile(new[lit], 99.9))))
        new = np.where(lit, new * level, aim)
    return np.where(lit, np.clip(new, 1e-6, 1.0), aim), m


def _traced_views(result, metrics, arrays, e_per_area, ref, e_photon) -> dict:
    """Red and cyan views of the design screen as traced, and the variance of one bin.

    The views are those :func:`anaglyph_caustics.simulation.run.analyse` gave the screen
    metrics (its ``sun_bin_channels``, the direct sun's energy in one bin behind each
    filter); ``e_per_area``, ``ref`` and ``e_photon`` are :func:`round_errors`' (the
    sun's energy per unit area of the emission, :func:`~.simulation.run.sun_reference`
    and the labelled photons' energy).

    Returns
    -------
    dict
        ``red``, ``cyan`` (Hs, Ws): the views in units of the direct sun behind the same
        filter; ``unit_red``, ``unit_cyan``: photon-noise variance of a bin per unit of
        its value (a bin's value v has variance ``v · unit``: Poisson counts of photons
        of the run's mean energy behind the filter, the filter's spread of weights by its
        Kish fraction); ``ideal``: the screen metrics' ideal views ``(red, cyan)``, or
        None where they made none.
    """
    names = tuple(metrics["channel_names"])
    s = int(metrics["screens"]["design_index"])
    sun_bin = metrics["exposure"]["sun_bin_channels"]
    x0, x1, y0, y1 = (float(v) for v in result.extent)
    hs, ws = result.grid_shape
    bin_area = (x1 - x0) / ws * (y1 - y0) / hs
    e_mean = float(np.mean(e_photon))
    img = np.asarray(result.images, float)[s]
    out = {"ideal": (arrays["screen_ideal_red"], arrays["screen_ideal_cyan"])
           if "screen_ideal_red" in arrays else None}
    for k, name in ((0, "red"), (1, "cyan")):
        b = float(sun_bin[name])
        if not b > 0:
            out[name], out[f"unit_{name}"] = np.zeros((hs, ws)), 0.0
            continue
        out[name] = img[..., names.index(name)] / b
        frac = float(ref["filter_sample_fraction"][k]) or 1.0
        # a photon of energy e behind the filter carries e T(λ): the bin's energy E has
        # variance E e E[T²]/E[T] = E e E[T] / k, in units of sun_bin = e_area A E[T]
        out[f"unit_{name}"] = e_mean / (frac * e_per_area * bin_area)
    return out


def screen_light(view_red, view_cyan, design, extent, *, sun_diameter, unit_red=0.0,
                 unit_cyan=0.0, ideal=None) -> dict:
    """Each prism's light where it lands on the screen, traced and ideal.

    The views are smoothed as :func:`anaglyph_caustics.simulation.screen.screen_metrics`
    smooths them (σ a quarter of the sun's blur diameter) and compared with the same
    ideal views of the target (:func:`~anaglyph_caustics.simulation.screen.ideal_views`).
    Each filter's traced view T is fitted by ``a V + c`` of its ideal view V over the
    image area (least squares); the views' Pearson correlation is blind to a and c, so
    the traced light is taken relative to that fit, ``(T − c) / a``. Pixel (r, c)'s
    light is read where its target puts it, the red at ``x − D/2`` and the cyan at
    ``x + D/2`` on its row's centre line (bilinear), and the two filters are added.

    Parameters
    ----------
    view_red, view_cyan : ndarray of shape (Hs, Ws)
        Traced views on the design screen, units of the direct sun behind each filter.
    design : LensDesign
        Supplies the targets (intensity, disparity, active pixels, pixel grid, S).
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the views' grid, metres.
    sun_diameter : float
        Angular diameter of the sun, radians.
    unit_red, unit_cyan : float
        Photon-noise variance of a bin per unit of its value (0: no noise).
    ideal : tuple of 2 ndarray of shape (Hs, Ws), optional
        The ideal red and cyan views on this grid, as the screen metrics rendered them
        (default: rendered here).

    Returns
    -------
    dict
        ``traced`` and ``ideal`` (H, W): the traced light relative to the fit and the
        ideal light at each pixel's landing places (units of the direct sun, red plus
        cyan; 0 at inactive pixels); ``sigma`` (H, W): the photon noise of ``traced``;
        ``slope``, ``offset``: {red, cyan}, the fit's a and c; ``correlation`` and
        ``correlation_noise``: {red, cyan}, the views' correlation with the ideal views
        over the image area (that of the screen metrics) and its photon noise (standard
        deviation, to first order in the noise about the traced views: on the large
        side).
    """
    from scipy.ndimage import correlate1d, gaussian_filter1d, map_coordinates

    from .simulation import screen as scr

    red = np.asarray(view_red, float)
    cyan = np.asarray(view_cyan, float)
    hs, ws = red.shape
    x0, x1, y0, y1 = (float(v) for v in extent)
    bin_x, bin_y = (x1 - x0) / ws, (y1 - y0) / hs
    blur = scr.sun_blur_diameter(float(design.screen_distance), float(sun_diameter))
    sigma = 0.25 * blur / bin_x
    active = np.asarray(design.active, bool)
    d_t = np.where(active, np.asarray(design.target_disparity, float), 0.0)
    if ideal is None:
        ideal = scr.ideal_views(design, extent, (hs, ws), blur_diameter=blur,
                                views_only=True)
    i_red, i_cyan = (np.asarray(v, float) for v in ideal)
    rng = float(np.max(np.abs(d_t[active]))) if active.any() else 0.0
    area = scr.image_area(design, extent, (hs, ws), rng, blur)
    if not area.any():
        area = np.ones((hs, ws), bool)
    px = np.asarray(design.pixel_x, float)[None, :]
    rows = np.broadcast_to((y1 - np.asarray(design.pixel_y, float)[:, None]) / bin_y - 0.5,
                           d_t.shape)
    # the squared weights of the smoothing's one-dimensional kernel (an impulse smoothed)
    half = int(4.0 * sigma + 0.5) + 1
    k1 = gaussian_filter1d(np.eye(1, 2 * half + 1, half)[0], sigma, mode="constant") \
        if sigma > 0 else np.ones(1)
    k2 = k1 ** 2
    # correlation of neighbouring smoothed bins (their kernels' overlap), for the
    # variance of a bilinear reading between them
    rho = float(np.sum(k1[1:] * k1[:-1]) / np.sum(k2)) if k1.size > 1 else 0.0

    def mix(f):
        return (1.0 - f) ** 2 + f ** 2 + 2.0 * rho * f * (1.0 - f)

    traced = np.zeros(d_t.shape)
    ideal = np.zeros(d_t.shape)
    var = np.zeros(d_t.shape)
    slope, offset, corr, corr_noise = {}, {}, {}, {}
    for name, t, v, sign, unit in (("red", red, i_red, -1.0, unit_red),
                                   ("cyan", cyan, i_cyan, 1.0, unit_cyan)):
        t_s, v_s = scr.smooth(t, sigma), scr.smooth(v, sigma)
        x, y = v_s[area], t_s[area]
        dx, dy = x - x.mean(), y - y.mean()
        sxx, syy = float(np.sum(dx * dx)), float(np.sum(dy * dy))
        a = float(np.sum(dx * dy) / sxx) if sxx > 0 else 1.0
        a = a if a > 0 else 1.0
        c = float(y.mean() - a * x.mean())
        slope[name], offset[name] = a, c
        r = float(np.sum(dx * dy) / math.sqrt(sxx * syy)) if sxx > 0 and syy > 0 else 0.0
        corr[name] = r
        # the correlation's photon noise: its gradient g with respect to the smoothed
        # view, carried back through the smoothing onto the bins' own variances. Taken
        # at the traced view, so that the noise's own square counts as a fluctuation
        # too: on the large side (by about 1.4 on a view whose error is all photon
        # noise, 1.2 with a 20 % error on half of it), not below
        g = np.zeros(t.shape)
        if sxx > 0 and syy > 0:
            g[area] = dx / math.sqrt(sxx * syy) - r * dy / syy
        v_bin = np.maximum(t, 0.0) * unit
        corr_noise[name] = float(math.sqrt(np.sum(v_bin * scr.smooth(g, sigma) ** 2)))
        cols = (px + sign * 0.5 * d_t - x0) / bin_x - 0.5
        at = np.array([rows.ravel(), cols.ravel()])
        traced += (map_coordinates(t_s, at, order=1, mode="nearest").reshape(d_t.shape)
                   - c) / a
        ideal += map_coordinates(v_s, at, order=1, mode="nearest").reshape(d_t.shape)
        if unit > 0:
            # variance of the smoothed bin: the bins' variances under the square of the
            # smoothing's own (separable) kernel
            v_var = v_bin
            for axis in (0, 1):
                v_var = correlate1d(v_var, k2, axis=axis, mode="constant")
            var += map_coordinates(v_var, at, order=1, mode="nearest").reshape(
                d_t.shape) * mix(np.mod(rows, 1.0)) * mix(np.mod(cols, 1.0)) / a ** 2
    out = {k: np.where(active, v, 0.0) for k, v in
           (("traced", traced), ("ideal", ideal), ("sigma", np.sqrt(var)))}
    out.update(slope=slope, offset=offset, correlation=corr, correlation_noise=corr_noise)
    return out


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
