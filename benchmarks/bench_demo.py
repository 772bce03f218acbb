"""Benchmark of the demo: run time per stage and the size of the report.

Runs ``anaglyph_caustics.api.demo`` (design → every fabrication file → simulation →
report) into a temporary folder, at the demo's default size unless told otherwise, and
prints the seconds of every stage, the total, the report's size and the largest files.
It never passes or fails on time. Numba compiles its kernels on the first run of a fresh
installation (cached on disk afterwards); ``--repeat 2`` shows the cold and warm runs.

    python benchmarks/bench_demo.py [--example motorcycle] [--width 200] [--photons N]
                                    [--fill-weight W]

Stages may overlap: the demo writes the fabrication files in a thread beside the preview
and the simulation (``api.BESIDE_MAX_VERTICES``), so their times add up to more than the
total. ``--compare-serial`` runs the demo that way and with every stage one after the
other (``BESIDE_MAX_VERTICES = 0``), alternately, in one process.

The demo traces with importance-sampled emission (``SimulationParameters.fill_weight``
``api.DEMO_FILL_WEIGHT``, 8 M photons): the direct light on the screen has about the noise
of 60 M uniformly emitted photons (``bench_noise.py``). ``--photons 60000000
--fill-weight 1`` runs the demo with uniform emission at that noise, for comparison.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from anaglyph_caustics import api
from anaglyph_caustics.simulation import SimulationParameters


def _mib(n):
    return n / 2**20


def run_once(example, width, photons, folder, fill_weight=api.DEMO_FILL_WEIGHT):
    stages = api.Stages()
    t0, c0 = time.perf_counter(), time.process_time()
    sim = SimulationParameters(photons=photons, fill_weight=fill_weight)
    out = api.demo(folder, example=example, width=width, simulation=sim, stages=stages)
    total = time.perf_counter() - t0, time.process_time() - c0
    return out, stages, total


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--example", default="motorcycle")
    p.add_argument("--width", type=int, default=api.DEMO_WIDTH)
    p.add_argument("--photons", type=int, default=api.DEMO_PHOTONS)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--fill-weight", type=float, default=api.DEMO_FILL_WEIGHT)
    p.add_argument("--compare-serial", action="store_true",
                   help="also run each repeat with the stages one after the other")
    args = p.parse_args(argv)
    print(f"demo benchmark: example {args.example}, width {args.width} px, "
          f"{args.photons:,} photons, fill weight {args.fill_weight:g}; "
          f"{platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        beside = api.BESIDE_MAX_VERTICES
        modes = ("beside", "serial") if args.compare_serial else ("beside",)
        for k in range(args.repeat * len(modes)):
            mode = modes[k % len(modes)]
            api.BESIDE_MAX_VERTICES = beside if mode == "beside" else 0
            folder = Path(tmp) / f"demo{k}"
            out, stages, total = run_once(args.example, args.width, args.photons, folder,
                                          args.fill_weight)
            api.BESIDE_MAX_VERTICES = beside
            label = f"run {k // len(modes) + 1}" + (f" ({mode})" if args.compare_serial else "")
            print(f"\n{label + ':':<18} wall clock   CPU (all threads)")
            for name, sec in stages.times.items():
                print(f"  {name:<24} {sec:8.2f} s {stages.cpu_times[name]:8.2f} s")
            print(f"  {'total':<24} {total[0]:8.2f} s {total[1]:8.2f} s")
            print(f"  load average after the run: {os.getloadavg()[0]:.2f}")
            report = out / "report.html"
            print(f"  report.html              {_mib(report.stat().st_size):8.2f} MiB")
            files = sorted((f for f in out.rglob("*") if f.is_file()),
                           key=lambda f: -f.stat().st_size)
            size = sum(f.stat().st_size for f in files)
            print(f"  whole folder             {_mib(size):8.2f} MiB in {len(files)} files; "
                  "largest:")
            for f in files[:6]:
                print(f"    {f.relative_to(out).as_posix():<26} {_mib(f.stat().st_size):8.2f} MiB")


if __name__ == "__main__":
    main()
