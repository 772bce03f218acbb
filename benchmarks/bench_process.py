"""Benchmark of the fabrication-process path: the constrained design, the geometry, the
as-fabricated outline, and what the tool costs in the traced caustic.

Prints figures; never passes or fails on time. Run::

    python benchmarks/bench_process.py              # all figures
    python benchmarks/bench_process.py --quick      # timings only, no tracing

(a) the 400-px motorcycle under ``--process laser`` (rows of 4 mm, caustic as wide as the
    screen distance): wall and CPU seconds of the constrained design plus the geometry,
    and of the as-fabricated outline, warm, best of ``--repeat`` (targets ≤ 2 s and
    ≤ 1 s);
(b) each built-in example under the laser preset at its demo width, traced with
    ``--photons`` photons through the as-designed and the as-fabricated outline: the
    intensity correlation with the target and the mean disparity error as a percentage
    of the disparity range (targets, as fabricated: ≥ 0.9 and ≤ 5 %).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def _timed(fn, repeat):
    best = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        dt = (time.perf_counter() - t0, time.process_time() - c0)
        best = dt if best is None or dt[0] < best[0] else best
    return out, best


def bench_timings(repeat):
    from anaglyph_caustics import geometry as g
    from anaglyph_caustics.api import _process_grid
    from anaglyph_caustics.constrained import constrain
    from anaglyph_caustics.design import design
    from anaglyph_caustics.examples import load_example
    from anaglyph_caustics.inputs import example_parameters
    from anaglyph_caustics.parameters import DesignParameters
    from anaglyph_caustics.process import get_process

    laser = get_process("laser")
    inten, cue, info = load_example("motorcycle", width=400)
    params = example_parameters(DesignParameters(intensity_encoding="srgb"), inten)
    params, inten, cue = _process_grid(params, inten, cue, laser, None)
    des = design(inten, cue, params, cue_kind=info["cue_kind"])
    gp = g.GeometryParameters().for_process(laser)
    geom = g.build_geometry(constrain(des, laser)[0], gp)  # warm the kernels

    def constrained_and_geometry():
        d, _ = constrain(des, laser, alignment=gp.alignment)
        return g.build_geometry(d, gp)

    geom, (wall, cpu) = _timed(constrained_and_geometry, repeat)
    print(f"(a) 400-px motorcycle, laser: {inten.shape[0]} rows × {inten.shape[1]} columns, "
          f"{geom.reports['prisms']} prisms")
    print(f"    constrained design + geometry: {wall:.2f} s wall, {cpu:.2f} s CPU "
          "(target ≤ 2 s)")
    fab = getattr(g, "as_fabricated", None)
    if fab is not None:
        fab(geom, laser)
        _, (wall, cpu) = _timed(lambda: fab(geom, laser), repeat)
        print(f"    as-fabricated outline:         {wall:.2f} s wall, {cpu:.2f} s CPU "
              "(target ≤ 1 s)")


def bench_traced(photons, seed):
    from anaglyph_caustics import api
    from anaglyph_caustics.parameters import DesignParameters
    from anaglyph_caustics.process import get_process
    from anaglyph_caustics.simulation import SimulationParameters

    laser = get_process("laser")
    print(f"(b) traced, {photons:.3g} photons, seed {seed}: intensity correlation with the "
          "target / mean disparity error (% of the range)")
    print(f"    {'example':<12} {'as designed':>22} {'as fabricated':>22}")
    for name, width in (("circle", 48), ("planes", 120), ("motorcycle", 200)):
        with tempfile.TemporaryDirectory() as tmp:
            enc = "srgb" if name == "motorcycle" else "linear"
            lens = api.design_lens(example=name, width=width, out=Path(tmp) / "lens",
                                   params=DesignParameters(intensity_encoding=enc),
                                   process=laser, formats=())
            row = []
            for outline in ("as-designed", "as-fabricated"):
                m = api.simulate(lens, SimulationParameters(photons=photons, seed=seed,
                                                            outline=outline))
                row.append(f"{m['intensity_correlation_target']:.4f} / "
                           f"{m['disparity_error_mean_percent_of_range_target']:.2f} %")
            print(f"    {name:<12} {row[0]:>22} {row[1]:>22}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--photons", type=float, default=20e6)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="timings only")
    a = ap.parse_args()
    bench_timings(a.repeat)
    if not a.quick:
        bench_traced(int(a.photons), a.seed)


if __name__ == "__main__":
    main()
