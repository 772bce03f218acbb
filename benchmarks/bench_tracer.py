"""Benchmark of the photon tracer (simulation.tracer.trace) on a 400-pixel-wide lens.

Prints, never passes or fails on time:

1. the numba cold compile (a fresh ``NUMBA_CACHE_DIR`` in a subprocess) and the first
   call with the cache;
2. photons per second, warm, on one screen (target: ≥ 20 million/s on 2 cores):
   wall clock of the whole ``trace`` call (geometry preparation included) and of its
   batch loop alone (``TraceResult.elapsed_s``), both threads; the same from CPU time;
   and one thread alone (``numba.set_num_threads(1)``), whose CPU time per photon
   hardly depends on what else the machine runs;
3. the cost of a 9-screen parallax sequence against one screen (target ≤ 1.3×): the
   first 9-screen run of the process, then ``--repeat`` (5) runs of each, one screen and
   nine screens alternating, with the ratio of the median and of the fastest runs (the
   machine is a shared VM whose speed drifts by ±20 % between runs, so one fast run can
   move the ratio of the fastest by 0.2), and the median and fastest photon rate of the
   one-screen runs;
4. peak memory at two photon counts (must not grow with the count: photons go in
   batches), as the traced Python/numpy peak (tracemalloc) and as the peak resident
   set of a fresh process.

The lens: the motorcycle example at 400 px through ``design.design`` and
``geometry.build_geometry`` (``--lens real``, the default when they work), or a
synthetic 400 × 270 lens of prisms with 20 % zigzag pixels (``--lens synthetic``, built
by ``tests/test_tracer_geometries.synthetic_lens``).

    python benchmarks/bench_tracer.py [--photons 10000000] [--lens real|synthetic] [--repeat 5]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def build_lens(kind, width=400):
    """(geometry, material, pixel_x, pixel_y, pixel_size, pixel_height, z_h, label)."""
    if kind == "real":
        from anaglyph_caustics import design as design_mod
        from anaglyph_caustics import examples
        from anaglyph_caustics.geometry import GeometryParameters, build_geometry
        from anaglyph_caustics.parameters import DesignParameters, Setup

        inten, cue, info = examples.load_example("motorcycle", width=width)
        s = info["suggested_setup"]
        params = DesignParameters(setup=Setup(s["screen_distance_m"], s["pixel_size_m"],
                                              s["row_height_m"]))
        d = design_mod.design(inten, cue, params, cue_kind=info["cue_kind"])
        g = build_geometry(d, GeometryParameters())
        st = params.setup
        return (g, params.material, d.pixel_x, d.pixel_y, st.pixel_size, st.pixel_height,
                st.screen_distance, f"motorcycle {d.shape[1]}x{d.shape[0]} (design + geometry)")
    sys.path.insert(0, str(ROOT / "tests"))
    from test_tracer_geometries import PMMA, synthetic_lens

    h, p, z_h = int(round(width * 270 / 400)), 0.5e-3, 0.2
    g = synthetic_lens(width, h, pixel_size=p, z_h=z_h, mean_shift=0.3, inactive=0.2)
    px = (np.arange(width) + 0.5 - width / 2) * p
    py = (h / 2 - np.arange(h) - 0.5) * p
    return g, PMMA, px, py, p, p, z_h, f"synthetic {width}x{h} (prisms + 20 % zigzag)"


def run_trace(lens, **kw):
    from anaglyph_caustics.simulation import SimulationParameters
    from anaglyph_caustics.simulation.tracer import TraceLens, trace

    g, mat, px, py, p, ph, z_h, _ = lens
    t = time.perf_counter()
    c = time.process_time()
    res = trace(TraceLens(g, mat, px, py, p, ph, z_h), SimulationParameters(**kw))
    run_trace.cpu = time.process_time() - c
    return res, time.perf_counter() - t


_CHILD = """
import resource, sys, time
sys.path.insert(0, {bench!r})
import bench_tracer as b
lens = b.build_lens({kind!r}, {width})
t = time.perf_counter()
b.run_trace(lens, photons={n}, batch_size={batch})
dt = time.perf_counter() - t
print(dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def child(kind, width, n, batch, env=None):
    code = _CHILD.format(bench=str(ROOT / "benchmarks"), kind=kind, width=width, n=n, batch=batch)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)
    dt, rss = out.stdout.split()[-2:]
    return float(dt), int(rss) / 1024.0  # s, MiB


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=10_000_000)
    ap.add_argument("--lens", choices=("real", "synthetic"), default="real")
    ap.add_argument("--width", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=5,
                    help="runs of one screen and of nine screens for the ratio (default 5)")
    args = ap.parse_args()

    import numba

    kind = args.lens
    t = time.perf_counter()
    try:
        lens = build_lens(kind, args.width)
    except Exception as exc:  # the real pipeline may not be there yet
        print(f"real lens unavailable ({type(exc).__name__}: {exc}); using the synthetic one")
        kind = "synthetic"
        lens = build_lens(kind, args.width)
    t_build = time.perf_counter() - t
    g = lens[0]
    n_seg = sum(len(r.vertices) for r in g.rows)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numba {numba.__version__} with {numba.get_num_threads()} threads, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    print(f"lens: {lens[-1]}; {len(g.rows)} rows, {n_seg} segments; built in {t_build:.1f} s")

    # 1. compile
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold, _ = child(kind, args.width, 1000, 1000, env)
    _, first = run_trace(lens, photons=1000)
    print(f"numba cold compile + first 1000 photons (fresh cache, subprocess): {cold:.1f} s")
    print(f"first call in this process (numba cache loaded): {first:.2f} s")

    # 2. photons per second, one screen, warm
    n = args.photons
    res1, t1 = run_trace(lens, photons=n)
    print()
    from anaglyph_caustics.simulation import SimulationParameters

    batch = SimulationParameters().batch_size
    print(f"photons: {n:,}, batch {batch:,} (the default), sun 0.533°, ASTM G173 400-700 nm")
    cpu1 = run_trace.cpu
    ncpu = os.cpu_count()
    print(f"one screen : {t1:7.2f} s  {n / t1 / 1e6:6.2f} million photons/s wall clock "
          f"(target >= 20); {cpu1:.2f} CPU-s, i.e. {ncpu * n / cpu1 / 1e6:.2f} M/s "
          f"if all {ncpu} cores were free")
    print(f"  batch loop alone (tracing + binning, TraceResult.elapsed_s): {res1.elapsed_s:.2f} s, "
          f"{n / res1.elapsed_s / 1e6:.2f} million photons/s wall clock; geometry "
          f"preparation and set-up {t1 - res1.elapsed_s:.2f} s")
    nthr = numba.get_num_threads()
    numba.set_num_threads(1)
    m1 = max(1_000_000, n // 5)
    best, loop = math.inf, math.inf
    for _ in range(2):
        r1, _ = run_trace(lens, photons=m1)
        best = min(best, run_trace.cpu)
        loop = min(loop, r1.elapsed_s)
    numba.set_num_threads(nthr)
    print(f"  one thread, {m1:,} photons: batch loop {loop / m1 * 1e9:.0f} ns per photon "
          f"(wall), whole call {best / m1 * 1e9:.0f} ns of CPU per photon; i.e. "
          f"{ncpu * m1 / loop / 1e6:.2f} (loop) / {ncpu * m1 / best / 1e6:.2f} (call) M/s "
          f"on {ncpu} free cores")
    print(f"  fates: direct {res1.to_screen_direct / n:.3f}, ghost {res1.to_screen_ghost / n:.3f}, "
          f"returned {res1.returned_up / n:.3f}, side {res1.lost_side / n:.4f}, "
          f"stray {res1.stray_max_bounces / n:.4f}")

    # 3. nine screens
    z_h = lens[6]
    dists = tuple(np.linspace(0.8, 1.2, 9) * z_h)
    _, t9c = run_trace(lens, photons=n, screen_distances=dists)
    cpu9c = run_trace.cpu
    w1, c1, w9, c9 = [t1], [cpu1], [], []
    for _ in range(max(1, args.repeat)):
        _, t = run_trace(lens, photons=n, screen_distances=dists)
        w9.append(t)
        c9.append(run_trace.cpu)
        if len(w1) < args.repeat:
            _, t = run_trace(lens, photons=n)
            w1.append(t)
            c1.append(run_trace.cpu)
    med = lambda v: float(np.median(v))  # noqa: E731
    print(f"nine screens: {med(w9):7.2f} s  {n / med(w9) / 1e6:6.2f} million photons/s "
          f"(median of {len(w9)}); cost ratio 9 screens / 1 screen (target <= 1.3): median "
          f"{med(w9) / med(w1):.2f} wall, {med(c9) / med(c1):.2f} CPU; fastest "
          f"{min(w9) / min(w1):.2f} wall, {min(c9) / min(c1):.2f} CPU")
    print("  runs, wall s: one screen " + ", ".join(f"{v:.2f}" for v in w1)
          + "; nine screens " + ", ".join(f"{v:.2f}" for v in w9))
    print(f"  one screen over these {len(w1)} runs (the first is the one above): median "
          f"{n / med(w1) / 1e6:.2f}, fastest {n / min(w1) / 1e6:.2f} million photons/s "
          "wall clock, whole call")
    print(f"  the first 9-screen run of the process: {t9c:.2f} s, ratio {t9c / t1:.2f} wall, "
          f"{cpu9c / cpu1:.2f} CPU (its ~300 MiB of screen arrays are new to the process)")

    # 4. memory
    print()
    for m in (max(batch, n // 4), n):  # both at least one full batch
        tracemalloc.start()
        run_trace(lens, photons=m)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        _, rss = child(kind, args.width, m, batch)
        print(f"peak memory at {m:>12,} photons: traced arrays {peak / 2**20:7.1f} MiB, "
              f"process peak RSS {rss:7.1f} MiB")
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
