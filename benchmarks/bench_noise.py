"""Time to a given noise: uniform emission against importance-sampled emission.

For the demo lens (the built-in motorcycle, 200 px, sRGB-encoded) and a lens whose
background sits at the maximum angle (the same image designed with ``screen_depth = 0``:
the nearest point on the screen, everything else behind it, so the background's prisms
have the largest angle), traces ``--photons`` photons with uniform emission and with
``fill_weight`` = each of ``--fill-weights`` (few photons over the zigzag fill, each
carrying more energy), and prints, per run: the tracing time, the photons per second,
the share of photons reaching the screen directly, the noise (medians over the lit
pixels of the relative standard error of the intensity and of the standard error of the
disparity in percent of the disparity range, counting every pixel with at least two
photons' worth of light behind each filter), and the time each would need for 1 %
standard error (noise ∝ 1/√photons), from the wall time and from the CPU time of all
threads (steadier on a shared machine). The ratio of those times is the speed-up that
matters. Those standard errors count photons (1/√n): an upper bound of the noise of
stratified emission, whose photons are not independent, so ``--seeds K`` also measures
the noise itself, as the standard deviation over K independent runs of each pixel's
intensity and disparity, and the time to 1 % from it. Medians and 90th percentiles over
the pixels. It never passes or fails on time.

    python benchmarks/bench_noise.py [--photons 8000000] [--uniform-photons 32000000]
                                     [--fill-weights 0.1,0.03,0.01]
                                     [--seeds 4] [--seed-photons 2000000]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from anaglyph_caustics.design import design
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.geometry import GeometryParameters, build_geometry
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation import measure as meas
from anaglyph_caustics.simulation.run import sun_reference
from anaglyph_caustics.simulation.tracer import TraceLens, trace


def make_lens(width, **design_kw):
    intensity, cue, info = load_example("motorcycle", width=width)
    sp = Setup(screen_distance=0.2, pixel_size=0.2 / intensity.shape[1])  # as the CLI
    params = DesignParameters(setup=sp, intensity_encoding="srgb", **design_kw)
    lens = design(intensity, cue, params, cue_kind=info["cue_kind"])
    return lens, build_geometry(lens, GeometryParameters())


def noise(lens, geometry, params):
    sp = lens.params.setup
    t0, c0 = time.perf_counter(), time.process_time()
    res = trace(TraceLens.from_design(lens, geometry), params)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # a direct photon's energy, per pixel label: the weight of its pixel's facets
    e_direct = res.energy_per_photon * res.pixel_weight
    patch = res.irradiance * sp.pixel_size * sp.pixel_height
    ref = sun_reference(params, wavelength_grid=res.wavelength_grid, channels=res.channels,
                        names=res.channel_names)
    m = meas.measure(res.label_moments, screen_distances=res.screen_distances,
                     design_distance=sp.screen_distance, patch_energy=patch,
                     energy_per_photon=e_direct,
                     overall_intensity=lens.params.overall_intensity,
                     filter_sample_fraction=ref["filter_sample_fraction"], min_photons=2.0)
    _, stats = meas.compare_with_design(m, lens)
    s = int(np.argmin(np.abs(res.screen_distances - sp.screen_distance)))
    n_pix = res.label_moments[s, ..., 0, 0] / e_direct  # direct photons per pixel
    lit = np.asarray(lens.active, bool) & (n_pix > 0)
    rel = 1.0 / np.sqrt(n_pix[lit]) * 100  # % of the pixel's intensity
    i_err, i_p90 = float(np.median(rel)), float(np.percentile(rel, 90))
    d_range = float(stats["disparity_range_m"])
    se = m.disparity_stderr[lit]
    se = se[np.isfinite(se)]  # (none in the short warm-up run: too few photons a pixel)
    d_err = float(np.median(se)) / d_range * 100 if se.size else float("nan")  # % of range
    d_p90 = float(np.percentile(se, 90)) / d_range * 100 if se.size else float("nan")
    return {"wall": res.elapsed_s, "call": wall, "cpu": cpu,
            "rate": params.photons / res.elapsed_s,
            "direct": res.to_screen_direct / params.photons,
            "valid": float(stats["valid_fraction"]), "i_err": i_err, "d_err": d_err,
            "i_p90": i_p90, "d_p90": d_p90, "i_map": res.label_moments[s, ..., 0, 0],
            "d_map": m.disparity, "d_range": d_range}


def seed_noise(lens, geometry, weights, photons, seeds):
    """The noise measured, not modelled, for each fill weight of ``weights``.

    Per pixel, the standard deviation over ``seeds`` independent runs (``photons`` each,
    4× as many for uniform emission) of the direct intensity (relative to its mean) and
    of the disparity (% of the disparity range), on the pixels lit (disparity valid) in
    every run of every emission; medians and 90th percentiles over those pixels, and the
    mean CPU seconds of a run.
    """
    out = {}
    for fw in weights:
        runs = [noise(lens, geometry, SimulationParameters(
            photons=4 * photons if fw == 1.0 else photons, fill_weight=fw, seed=100 + k,
            screen_distances=(0.16, 0.2, 0.24))) for k in range(seeds)]
        out[fw] = (np.stack([r["i_map"] for r in runs]), np.stack([r["d_map"] for r in runs]),
                   float(np.mean([r["cpu"] for r in runs])), runs[0]["d_range"])
    lit = np.asarray(lens.active, bool)
    ok = lit.copy()
    for i, d, _, _ in out.values():
        lit &= np.all(i > 0, axis=0)
        ok &= np.all(np.isfinite(d), axis=0)
    res = {}
    for fw, (i, d, cpu, d_range) in out.items():
        rel = np.std(i[:, lit], axis=0, ddof=1) / np.mean(i[:, lit], axis=0) * 100
        dsd = np.std(d[:, ok], axis=0, ddof=1) / d_range * 100
        res[fw] = {"cpu": cpu, "i": float(np.median(rel)), "i90": float(np.percentile(rel, 90)),
                   "d": float(np.median(dsd)), "d90": float(np.percentile(dsd, 90)),
                   "lit": int(lit.sum()), "valid": int(ok.sum())}
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--width", type=int, default=200)
    p.add_argument("--photons", type=int, default=10_000_000)
    p.add_argument("--fill-weights", default="0.1,0.03")
    p.add_argument("--uniform-photons", type=int, default=None,
                   help="photons of the uniform run (default --photons): more, so that its "
                        "noise estimate is in the 1/sqrt(N) regime too")
    p.add_argument("--seeds", type=int, default=0,
                   help="also measure the noise from this many independent runs of each "
                        "emission (0: only the photon-count model)")
    p.add_argument("--seed-photons", type=int, default=2_000_000,
                   help="photons of each seeded run (4x as many for uniform emission)")
    args = p.parse_args(argv)
    weights = [1.0] + [float(v) for v in args.fill_weights.split(",")]
    print(f"noise benchmark: motorcycle {args.width} px, {args.photons:,} photons per run "
          f"({args.uniform_photons or args.photons:,} uniform); "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    lenses = {"demo lens": {}, "background at the maximum angle": {"screen_depth": 0.0}}
    for name, kw in lenses.items():
        lens, geometry = make_lens(args.width, **kw)
        print(f"\n== {name}: {int(lens.active.sum())} prisms, max |alpha| "
              f"{np.degrees(np.nanmax(np.abs(lens.alpha))):.1f} deg")
        print("fill_weight  trace s  CPU s  M photons/s  direct  I stderr %  D stderr %  "
              "s to 1 % I (wall, CPU)  s to 1 % D (wall, CPU)  less time I, D (CPU)  "
              "p90 I %, D %  less time at p90 I, D (CPU)")
        base = None
        # a first short run compiles nothing (cached) but warms the page cache and threads
        noise(lens, geometry, SimulationParameters(photons=200_000, screen_distances=(0.2,)))
        for fw in weights:
            n = args.uniform_photons if fw == 1.0 and args.uniform_photons else args.photons
            params = SimulationParameters(photons=n, fill_weight=fw,
                                          screen_distances=(0.16, 0.2, 0.24))
            r = noise(lens, geometry, params)
            t_i = [t * r["i_err"] ** 2 for t in (r["wall"], r["cpu"])]
            t_d = [t * r["d_err"] ** 2 for t in (r["wall"], r["cpu"])]
            t90 = (r["cpu"] * r["i_p90"] ** 2, r["cpu"] * r["d_p90"] ** 2)
            if base is None:
                base = (t_i[1], t_d[1], *t90)
            print(f"{fw:11.3g}  {r['wall']:7.2f}  {r['cpu']:5.1f}  {r['rate'] / 1e6:11.2f}  "
                  f"{r['direct']:6.3f}  {r['i_err']:10.2f}  {r['d_err']:9.3f}  "
                  f"{t_i[0]:10.0f} {t_i[1]:10.0f}  {t_d[0]:11.1f} {t_d[1]:11.1f}  "
                  f"x{base[0] / t_i[1]:.2f}, x{base[1] / t_d[1]:.2f}  "
                  f"{r['i_p90']:.2f}, {r['d_p90']:.3f}  "
                  f"x{base[2] / t90[0]:.2f}, x{base[3] / t90[1]:.2f}  "
                  f"(load {os.getloadavg()[0]:.1f})")
        if args.seeds >= 2:
            print(f"measured over {args.seeds} seeds ({args.seed_photons:,} photons a run, "
                  f"{4 * args.seed_photons:,} uniform): fill_weight  CPU s a run  I sd % "
                  "(median, p90)  D sd % (median, p90)  pixels  s to 1 % I, D (CPU)  "
                  "less time I, D (median), I, D (p90)")
            sbase = None
            for fw, q in seed_noise(lens, geometry, weights, args.seed_photons,
                                    args.seeds).items():
                t = [q["cpu"] * q[k] ** 2 for k in ("i", "d", "i90", "d90")]
                sbase = sbase or t
                print(f"{fw:11.3g}  {q['cpu']:5.2f}  {q['i']:6.2f} {q['i90']:6.2f}  "
                      f"{q['d']:6.3f} {q['d90']:6.3f}  {q['lit']} / {q['valid']}  "
                      f"{t[0]:8.0f} {t[1]:7.1f}  "
                      + "  ".join(f"x{b / v:.2f}" for b, v in zip(sbase, t, strict=True))
                      + f"  (load {os.getloadavg()[0]:.1f})", flush=True)

if __name__ == "__main__":
    main()
