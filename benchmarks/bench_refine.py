"""Benchmark of the traced refinement and the screen metrics, per built-in example.

For each example: design it (as ``design --example NAME``, with ``--design-wavelengths
filters``), time one refinement round and the whole ``design … --refine 3`` command
against the same command without it, then trace the unrefined and the refined lens with
a fresh seed (as ``simulate --seed``) and print the acceptance figures: the screen-space
disparity error and the matcher's floor (fractions of the range), the views' correlation
with the ideal views, the facet-labelled disparity error, its valid fraction and the
measured-over-designed disparity scale. Never passes or fails on time.

    python benchmarks/bench_refine.py [--examples circle,planes,motorcycle]
        [--photons 20000000] [--refine-photons 20000000] [--seed 11]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from anaglyph_caustics import api
from anaglyph_caustics import refine as R
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.simulation import SimulationParameters, spectra

WIDTHS = {"motorcycle": 200}  # the demo's lens; the others at their default size


def _params(example):
    p = DesignParameters(glasses=spectra.glasses_from_filters("pmma"))
    if example == "motorcycle":  # as the demo: a photograph, decoded from sRGB
        p = p.replace(intensity_encoding="srgb")
    return p


def _design(example, out, refine=None):
    stages = api.Stages()
    t0 = time.perf_counter()
    api.design_lens(example=example, width=WIDTHS.get(example), out=out,
                    params=_params(example), refine=refine, stages=stages, overwrite=True)
    return time.perf_counter() - t0, stages


def _figures(metrics):
    s = metrics["screen"]
    return {
        "screen disparity error mean / p95 (% of range)":
            f"{100 * s['disparity_error_fraction_of_range']['mean']:.2f} / "
            f"{100 * s['disparity_error_fraction_of_range']['p95']:.1f}",
        "matcher floor mean (% of range)":
            f"{100 * s['matcher_floor_fraction_of_range']['mean']:.2f}",
        "matched / counted pixels":
            f"{s['matched_fraction']:.2f} / {s['disparity_error_fraction_of_range']['count']}",
        "view correlation red / cyan":
            f"{s['view_correlation']['red']:.4f} / {s['view_correlation']['cyan']:.4f}",
        "view SSIM red / cyan": f"{s['view_ssim']['red']:.3f} / {s['view_ssim']['cyan']:.3f}",
        "facet disparity error mean (% of range)":
            f"{100 * metrics['disparity_error_target_fraction_of_range']['mean']:.2f}",
        "facet valid fraction": f"{metrics['disparity_valid_fraction']:.3f}",
        "measured / designed disparity scale":
            f"{metrics['disparity_measured_vs_designed_slope']:.4f}",
        "intensity correlation with target (facet)":
            f"{metrics['intensity_correlation_target']:.4f}",
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", default="circle,planes,motorcycle")
    p.add_argument("--photons", type=int, default=20_000_000)
    p.add_argument("--refine-photons", type=int, default=20_000_000)
    p.add_argument("--seed", type=int, default=11)
    a = p.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; load {os.getloadavg()}")
    # the design screen only: the figures below are all taken there
    sim = SimulationParameters(photons=a.photons, seed=a.seed, screen_distances=(0.2,))
    rp = R.RefineParameters(rounds=3, photons=a.refine_photons)
    with tempfile.TemporaryDirectory() as tmp:
        for ex in a.examples.split(","):
            plain, refined = Path(tmp) / f"{ex}-plain", Path(tmp) / f"{ex}-refined"
            t_plain, _ = _design(ex, plain)
            t_ref, st = _design(ex, refined, refine=rp)
            import json

            rec = json.loads((refined / "refinement" / "refinement.json").read_text())
            rounds = [r["seconds"] for r in rec["rounds"]]
            print(f"\n== {ex}: design {t_plain:.1f} s; with --refine 3 {t_ref:.1f} s "
                  f"(refinement {st.times.get('refinement', 0):.1f} s, "
                  f"{len(rounds)} rounds of {', '.join(f'{s:.1f}' for s in rounds)} s; "
                  f"{rec['stopped']})")
            for r in rec["rounds"]:
                print(f"   round {r['round']}: facet disparity error "
                      f"{100 * r['disparity_error']:.2f} ± {100 * r['disparity_error_noise']:.2f}"
                      f" %, intensity error {r['intensity_error']:.4f} ± "
                      f"{r['intensity_error_noise']:.4f}, position error "
                      f"{r['position_error']:.4f} ± {r['position_error_noise']:.4f} px, "
                      f"screen disparity error "
                      f"{100 * r['screen']['disparity_error_fraction_of_range']['mean']:.2f} %, "
                      f"view correlation {r['screen']['view_correlation']['red']:.4f} / "
                      f"{r['screen']['view_correlation']['cyan']:.4f}")
            out = {}
            for name, folder in (("before", plain), ("after --refine 3", refined)):
                t0 = time.perf_counter()
                m = api.simulate(folder, sim)
                out[name] = _figures(m)
                print(f"   simulate {name}: {time.perf_counter() - t0:.1f} s")
            for key in out["before"]:
                print(f"   {key:<48} {out['before'][key]:>22}   {out['after --refine 3'][key]:>22}")


if __name__ == "__main__":
    main()
