"""The whole ``simulate`` command against its own tracing, as the user waits for it.

Designs the demo lens once (the built-in motorcycle, 200 px wide, sRGB-encoded intensity),
then runs ``anaglyph-caustics simulate LENS --photons N`` in a fresh Python process, as a
user would, ``--repeat`` times, and prints for each run the wall time of the whole
command, the tracing time that the command itself records in ``metrics.json``
(``tracer.elapsed_s``: the photon batches, landing and binning), and their ratio. Then
one more run under ``cProfile`` prints the functions that cost most outside the tracing.
It never passes or fails on time.

    python benchmarks/bench_simulate.py [--width 200] [--photons 10000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cli(*args, profile=None):
    cmd = [sys.executable]
    if profile:
        cmd += ["-m", "cProfile", "-o", str(profile)]
    cmd += ["-m", "anaglyph_caustics.cli", *args]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--example", default="motorcycle")
    p.add_argument("--width", type=int, default=200)
    p.add_argument("--photons", type=int, default=10_000_000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--lens", help="an existing lens folder instead of designing one")
    args = p.parse_args(argv)
    print(f"simulate benchmark: {args.example} {args.width} px, {args.photons:,} photons; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        lens = Path(args.lens) if args.lens else Path(tmp) / "demo"
        if not args.lens:
            t = _cli("design", "--example", args.example, "--width", str(args.width),
                     "--intensity-encoding", "srgb", "-o", str(lens), "-q")
            print(f"design (all files): {t:.2f} s")
        sim = ["simulate", str(lens), "--photons", str(args.photons), "-q"]
        _cli(*sim)  # the numba cache, the page cache: as after the first run of an install
        print("run   whole command   tracing   ratio   load")
        for k in range(args.repeat):
            whole = _cli(*sim)
            m = json.loads((lens / "simulation" / "metrics.json").read_text())
            trace = m["tracer"]["elapsed_s"]
            print(f"{k + 1:>3}   {whole:10.2f} s  {trace:7.2f} s  {whole / trace:5.2f}×  "
                  f"{os.getloadavg()[0]:.2f}")
        prof = Path(tmp) / "simulate.prof"
        _cli(*sim, profile=prof)
        print("\nprofile of one run (cumulative seconds, top entries):")
        st = pstats.Stats(str(prof))
        st.sort_stats("cumulative").print_stats(28)


if __name__ == "__main__":
    main()
