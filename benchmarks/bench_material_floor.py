"""Benchmark of the screen disparity error against the floors the matcher and the material set.

For each example: design it (``design --example NAME --design-wavelengths filters``, with
``--refine 3`` unless ``--refine 0``), trace it with a fresh seed (as ``simulate --seed``)
through the chosen filters, and print the screen-space disparity error beside the
matcher's error on the ideal views (the sun-blur floor) and on the dispersed ideal views
(the material's floor: each pixel's light spread over the landing places of the
wavelengths its filter passes, Eqs. 1-2), all as fractions of the disparity range, and
the rms spread of a pixel's light by dispersion; then the same trace without its ghost
light (``simulate --no-ghost-light``: only photons that went top → one facet → screen),
to show what the light of every other path does to the views. Never passes or fails.

    python benchmarks/bench_material_floor.py [--examples circle,planes,motorcycle,shapes]
        [--filters wratten|narrowband] [--photons 20000000] [--refine 3]
        [--refine-photons 20000000] [--supersample 2] [--seed 11] [--passes-nm 2]
        [--fill-weight 1] [--max-angle-deg 40]

``--max-angle-deg`` designs with that largest facet angle (``DesignParameters.max_angle``)
and also prints each example's disparity range and its screen error in millimetres, for
comparing angles: a smaller one casts less ghost light and a sharper image of the sun,
over a smaller range.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from anaglyph_caustics import api
from anaglyph_caustics import refine as R
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.simulation import SimulationParameters, spectra

WIDTHS = {"motorcycle": 200}  # the demo's lens; the others at their default size


def _pct(v):
    return "nan" if v is None else f"{100 * v:.1f}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", default="circle,planes,motorcycle,shapes")
    p.add_argument("--filters", choices=sorted(spectra.FILTER_SETS), default="wratten")
    p.add_argument("--photons", type=int, default=20_000_000)
    p.add_argument("--refine", type=int, default=3)
    p.add_argument("--refine-photons", type=int, default=20_000_000)
    p.add_argument("--supersample", type=int, default=None)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--fill-weight", type=float, default=1.0,
                   help="importance-sampled emission (simulate --fill-weight) of the check "
                        "and of the refinement rounds")
    p.add_argument("--passes-nm", type=float, default=None,
                   help="trace monochromatic passes this many nm apart over the filters' "
                        "bands (where T ≥ 1 %% of its peak) instead of the whole sun's spectrum: "
                        "the photons go where the filters pass light (narrow filters)")
    p.add_argument("--max-angle-deg", type=float, default=None,
                   help="largest facet angle of the designs (default: the design default)")
    a = p.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; load {os.getloadavg()}")
    red, cyan = spectra.FILTER_SETS[a.filters]
    kw = {"filter_red": red, "filter_cyan": cyan, "photons": a.photons, "seed": a.seed,
          "screen_distances": (0.2,), "fill_weight": a.fill_weight}
    if a.supersample:
        kw["supersample"] = a.supersample
    if a.passes_nm:
        grid = np.arange(400.0, 700.0 + 1e-9, a.passes_nm) * 1e-9
        keep = np.zeros(grid.size, bool)
        for f in (red, cyan):
            t = f(grid)
            keep |= t >= 0.01 * t.max()
        kw["wavelengths"] = tuple(float(v) for v in grid[keep])
    sim = SimulationParameters(material_floor=True, **kw)
    passes = {k: kw[k] for k in ("wavelengths", "fill_weight") if k in kw}
    print(f"filters {a.filters}: {red.name} / {cyan.name}; {a.photons:.3g} photons, "
          f"seed {a.seed}, supersample {sim.supersample}, refine {a.refine}, "
          f"fill weight {sim.fill_weight:g}"
          + (f"; {len(sim.wavelengths)} monochromatic passes" if sim.wavelengths else ""))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for ex in a.examples.split(","):
            params = DesignParameters(glasses=spectra.glasses_from_filters("pmma", red, cyan))
            if ex == "motorcycle":  # as the demo: a photograph, decoded from sRGB
                params = params.replace(intensity_encoding="srgb")
            if a.max_angle_deg is not None:
                params = params.replace(max_angle=float(np.radians(a.max_angle_deg)))
            folder = Path(tmp) / ex
            t0 = time.perf_counter()
            rp = R.RefineParameters(rounds=a.refine, photons=a.refine_photons) \
                if a.refine else None
            api.design_lens(example=ex, width=WIDTHS.get(ex), out=folder, params=params,
                            refine=rp, overwrite=True,
                            refine_simulation=SimulationParameters(
                                filter_red=red, filter_cyan=cyan, **passes))
            t1 = time.perf_counter()
            full = api.simulate(folder, sim)
            s = full["screen"]
            t2 = time.perf_counter()
            direct = api.simulate(folder, sim.replace(ghost_light=False))["screen"]
            # the ghosts' share of the light on the screens (energy-weighted)
            ghost_share = 1.0 - full["direct_fraction"] / full["light_throughput"]
            same = s["disparity_floor_dispersed_on_same_pixels_fraction_of_range"]
            err_same = s["disparity_error_on_dispersed_pixels_fraction_of_range"]
            rows.append((ex, s, same, err_same, direct, ghost_share))
            print(f"\n== {ex}: design {t1 - t0:.1f} s, simulate {t2 - t1:.1f} s; "
                  f"{s['bins_per_pixel']:.3g} bins per pixel")
            print(f"   screen error {_pct(s['disparity_error_fraction_of_range']['mean'])} % "
                  f"(median {_pct(s['disparity_error_fraction_of_range']['median'])}), "
                  f"sun-blur floor {_pct(s['matcher_floor_fraction_of_range']['mean'])} %, "
                  f"matched {s['matched_fraction']:.2f}")
            print(f"   on the pixels resolved in both ideal views and the trace "
                  f"({err_same['count']}): error {_pct(err_same['mean'])} %, material floor "
                  f"{_pct(same['mean'])} %, gap {_pct(s['disparity_error_above_dispersed_floor'])}"
                  f" %; dispersed views resolved {s['dispersed_matched_fraction']:.2f}")
            d = s["dispersion_rms_fraction_of_range"]
            rng = float(s["disparity_range_m"])
            print(f"   largest facet angle {np.degrees(params.max_angle):.1f}°: disparity range "
                  f"{1e3 * rng:.2f} mm, screen error "
                  f"{1e3 * rng * s['disparity_error_fraction_of_range']['mean']:.2f} mm")
            print(f"   rms spread by dispersion red / cyan: {_pct(d['red'])} / {_pct(d['cyan'])}"
                  " % of the range")
            mag = s["sun_image_magnification"]
            print(f"   the sun's image through the prisms (m_x light-weighted mean red / cyan "
                  f"{mag['red_x_mean']:.2f} / {mag['cyan_x_mean']:.2f}, largest "
                  f"{mag['cyan_x_max']:.2f}): floor "
                  f"{_pct(s['disparity_floor_sun_image_fraction_of_range']['mean'])} %, on the "
                  f"bins matched there and in the trace "
                  f"{_pct(s['disparity_floor_sun_image_on_same_pixels_fraction_of_range']['mean'])}"
                  f" % against a traced "
                  f"{_pct(s['disparity_error_on_sun_image_pixels_fraction_of_range']['mean'])} %")
            print(f"   ghost light {100 * ghost_share:.1f} % of the screen's; without it "
                  f"(--no-ghost-light): screen error "
                  f"{_pct(direct['disparity_error_fraction_of_range']['mean'])} % (median "
                  f"{_pct(direct['disparity_error_fraction_of_range']['median'])}; "
                  f"{_pct(direct['disparity_error_on_sun_image_pixels_fraction_of_range']['mean'])}"
                  " % against the sun-image floor's "
                  f"{_pct(direct['disparity_floor_sun_image_on_same_pixels_fraction_of_range']['mean'])}"
                  " % on their bins), matched "
                  f"{direct['matched_fraction']:.2f}, views' correlation "
                  f"{direct['view_correlation']['red']:.4f} / "
                  f"{direct['view_correlation']['cyan']:.4f} against "
                  f"{s['view_correlation']['red']:.4f} / {s['view_correlation']['cyan']:.4f}")
    print("\n| example | screen error | sun-blur floor | material floor / traced error "
          "on its bins | rms spread red / cyan | sun-image floor / traced error on its bins "
          "| ghost light | without it: screen error, and against the sun-image floor |")
    for ex, s, same, err_same, direct, ghost_share in rows:
        d = s["dispersion_rms_fraction_of_range"]

        def si(m):
            f = m["disparity_floor_sun_image_on_same_pixels_fraction_of_range"]["mean"]
            e = m["disparity_error_on_sun_image_pixels_fraction_of_range"]["mean"]
            return f"{_pct(f)} / {_pct(e)} %"

        print(f"| {ex} | {_pct(s['disparity_error_fraction_of_range']['mean'])} % | "
              f"{_pct(s['matcher_floor_fraction_of_range']['mean'])} % | "
              f"{_pct(same['mean'])} / {_pct(err_same['mean'])} % | "
              f"{_pct(d['red'])} / {_pct(d['cyan'])} % | {si(s)} | {100 * ghost_share:.1f} % | "
              f"{_pct(direct['disparity_error_fraction_of_range']['mean'])} %; {si(direct)} |")
    print(json.dumps({"filters": a.filters, "photons": a.photons}))


if __name__ == "__main__":
    main()
