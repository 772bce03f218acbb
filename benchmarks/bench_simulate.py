"""The whole ``simulate`` command against its own tracing, as the user waits for it.

Designs the demo lens once (the built-in motorcycle, 200 px wide, sRGB-encoded intensity),
then runs ``anaglyph-caustics simulate LENS --photons N`` in a fresh Python process, as a
user would, ``--repeat`` times, and prints for each run the wall time of the whole
command, the tracing time that the command itself records in ``metrics.json``
(``tracer.elapsed_s``: the photon batches, landing and binning), their ratio, and the
CPU seconds of the command (all threads, steadier on a shared machine). Then one run
with the stages timed inside the process (wall and CPU: imports, the lens, numba loading
its cached kernels, the tracing, the screen-space metrics, the files) shows where the
rest goes, and one more run under ``cProfile`` prints the functions that cost most. The
screen-space metrics run in a thread beside the rest of ``analyse``, and the pictures are
encoded in threads: a stage's CPU seconds are the whole process's while it runs, and
cProfile sees the main thread only.
It never passes or fails on time.

    python benchmarks/bench_simulate.py [--width 200] [--photons 10000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Run in a fresh process: the CLI with its stages wrapped in timers (wall, CPU), printed
# at the end. The stages nest: numba's loading is inside the tracing, which is inside
# trace_lens; "imports" is the interpreter's start-up to the CLI module.
_STAGES = r"""
import functools, importlib, os, sys, time
w0, c0 = time.perf_counter(), time.process_time()
from anaglyph_caustics import cli
log = [("import the CLI (numpy, the package)", time.perf_counter() - w0,
        time.process_time() - c0)]
def wrap(mod, name, label):
    m = importlib.import_module("anaglyph_caustics." + mod)
    f = getattr(m, name)
    @functools.wraps(f)
    def g(*a, **k):
        w, c = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            log.append((label, time.perf_counter() - w, time.process_time() - c))
    setattr(m, name, g)
for mod, name, label in [
        ("cli", "build_parser", "argument parser (imports numba)"),
        ("lens", "read_lens_folder", "read lens.json + lens.npz"),
        ("simulation.tracer", "prepare_geometry", "  numba loads its cached kernels"),
        ("simulation.tracer", "trace", "tracer.trace (whole call)"),
        ("simulation.screen", "ideal_views", "  ideal views"),
        ("simulation.screen", "match_disparity", "  stereo matcher (per pair)"),
        ("simulation.screen", "view_metrics", "  correlation, SSIM (per view)"),
        ("simulation.run", "_screen_metrics", "screen-space metrics (thread)"),
        ("simulation.run", "analyse", "analyse (pictures, maps, metrics)"),
        ("simulation.run", "write_outputs", "write the files")]:
    wrap(mod, name, label)
try:
    cli.main(sys.argv[1:])
except SystemExit as exc:
    if exc.code:
        raise
log.append(("whole process", time.perf_counter() - w0, time.process_time() - c0))
for label, w, c in log:
    print(f"  {label:<38} {w:7.2f} s {c:7.2f} s")
"""


def _cli(*args, profile=None, stages=False):
    cmd = [sys.executable]
    if profile:
        cmd += ["-m", "cProfile", "-o", str(profile)]
    cmd += ["-c", _STAGES] if stages else ["-m", "anaglyph_caustics.cli"]
    cmd += list(args)
    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=None if stages else subprocess.DEVNULL)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return time.perf_counter() - t0, cpu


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
            t, _ = _cli("design", "--example", args.example, "--width", str(args.width),
                        "--intensity-encoding", "srgb", "-o", str(lens), "-q")
            print(f"design (all files): {t:.2f} s")
        sim = ["simulate", str(lens), "--photons", str(args.photons), "-q"]
        _cli(*sim)  # the numba cache, the page cache: as after the first run of an install
        print("run   whole command (CPU)      tracing   ratio   load")
        ratios = []
        for k in range(args.repeat):
            whole, cpu = _cli(*sim)
            m = json.loads((lens / "simulation" / "metrics.json").read_text())
            trace = m["tracer"]["elapsed_s"]
            ratios.append(whole / trace)
            print(f"{k + 1:>3}   {whole:10.2f} s ({cpu:5.2f} s)  {trace:7.2f} s  "
                  f"{whole / trace:5.2f}×  {os.getloadavg()[0]:.2f}")
        print(f"median ratio whole command / tracing: {sorted(ratios)[len(ratios) // 2]:.2f}× "
              "(target ≤ 1.5×)")
        print("\nstages of one run, inside the process:   wall       CPU")
        _cli(*sim, stages=True)
        prof = Path(tmp) / "simulate.prof"
        _cli(*sim, profile=prof)
        print("\nprofile of one run (cumulative seconds, top entries):")
        st = pstats.Stats(str(prof))
        st.sort_stats("cumulative").print_stats(28)


if __name__ == "__main__":
    main()
