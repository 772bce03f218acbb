"""Benchmark of the demo: run time per stage and the size of the report.

Runs ``anaglyph_caustics.api.demo`` (design → every fabrication file → simulation →
report) into a temporary folder, at the demo's default size unless told otherwise, and
prints the seconds of every stage, the total, the report's size and the largest files.
It never passes or fails on time. Numba compiles its kernels on the first run of a fresh
installation (cached on disk afterwards); ``--repeat 2`` shows the cold and warm runs.

    python benchmarks/bench_demo.py [--example motorcycle] [--width 200] [--photons N]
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


def run_once(example, width, photons, folder):
    stages = api.Stages()
    t0, c0 = time.perf_counter(), time.process_time()
    out = api.demo(folder, example=example, width=width,
                   simulation=SimulationParameters(photons=photons), stages=stages)
    total = time.perf_counter() - t0, time.process_time() - c0
    return out, stages, total


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--example", default="motorcycle")
    p.add_argument("--width", type=int, default=api.DEMO_WIDTH)
    p.add_argument("--photons", type=int, default=api.DEMO_PHOTONS)
    p.add_argument("--repeat", type=int, default=1)
    args = p.parse_args(argv)
    print(f"demo benchmark: example {args.example}, width {args.width} px, "
          f"{args.photons:,} photons; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            folder = Path(tmp) / f"demo{k}"
            out, stages, total = run_once(args.example, args.width, args.photons, folder)
            print(f"\nrun {k + 1}:            wall clock   CPU (all threads)")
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
