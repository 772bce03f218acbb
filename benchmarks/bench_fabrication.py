"""Fabrication files of a 400-pixel-wide lens: time per step, CPU time, sizes, triangles.

Prints figures; never passes or fails on time. The lens is built by the real pipeline,
as the performance budget asks (geometry and all files within 1 s of the design):
the built-in ``motorcycle`` example at 400 px width, designed with 0.5 mm pixels, its
rows built by :func:`anaglyph_caustics.geometry.build_geometry` with the default
parameters, then :func:`anaglyph_caustics.exchange.write_fabrication_files` on
1000 × 600 mm sheets, with the default formats (svg, dxf, stl, 3mf) and with all six
(``--formats all`` adds ply and obj). With ``--synthetic`` a random stress lens
(:func:`anaglyph_caustics.testing.geometry.synthetic_geometry`, 270 rows of ~2,000 to
3,000 vertices whose neighbours cross everywhere) is measured too.

The solid's writers run in worker threads while the SVG/DXF are written, so the step
times overlap: their sum exceeds the wall time. CPU time (all threads) is printed next
to the wall time because other jobs may share the machine.

With ``--command 400,740`` the whole command a user waits for is measured too:
``anaglyph-caustics design --example motorcycle --width W`` with all default files, in a
fresh process each (a wrapper process reads its child's wall time, CPU time of all
threads and peak resident memory), then its stage times from ``run.json`` and the size
of every file it wrote.

Usage::

    python benchmarks/bench_fabrication.py [--width 400] [--repeat 2] [--synthetic]
                                           [--command 400,740]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from anaglyph_caustics.exchange import FORMATS, FabricationParameters, write_fabrication_files
from anaglyph_caustics.testing.geometry import synthetic_geometry


def _clock():
    return time.perf_counter(), time.process_time()


def _since(t0):
    w, c = _clock()
    return w - t0[0], c - t0[1]


def _files(geometry, params, repeat):
    """Best of ``repeat`` runs of write_fabrication_files: (wall, cpu, info)."""
    best = None
    for _ in range(repeat):
        folder = tempfile.mkdtemp(prefix="bench-fab-")
        try:
            t0 = _clock()
            info = write_fabrication_files(geometry, folder, params=params, timings=True)
            wall, cpu = _since(t0)
        finally:
            shutil.rmtree(folder)
        if best is None or wall < best[0]:
            best = (wall, cpu, info)
    return best


def _report(name, geometry, build, params, repeat):
    n_v = sum(len(r.vertices) for r in geometry.rows)
    print(f"\n== {name}: {len(geometry.rows)} rows, {n_v} outline vertices "
          f"({n_v / len(geometry.rows):.0f} per row)")
    wall, cpu, info = _files(geometry, params, repeat)
    print(f"triangles {info['triangles']}, vertices {info['vertices']}, sheets "
          f"{info['sheets']}, volume {info['volume_m3'] * 1e6:.2f} cm³, mass "
          f"{info['mass_kg'] * 1e3:.1f} g")
    print(f"{'step':22s} {'wall s':>8s}")
    if build is not None:
        print(f"{'geometry (rows)':22s} {build[0]:8.3f}   (CPU {build[1]:.3f} s)")
    for k, v in info["seconds"].items():
        print(f"{k:22s} {v:8.3f}")
    print(f"{'files total':22s} {wall:8.3f}   (CPU {cpu:.3f} s, best of {repeat})")
    if build is not None:
        print(f"{'geometry + files':22s} {build[0] + wall:8.3f}   (CPU {build[1] + cpu:.3f} s; "
              "target: 1.5 s)")
    print(f"peak RSS of this process so far: "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.2f} GB")
    print(f"{'file':22s} {'MB':>8s}")
    for k, v in info["files"].items():
        if not k.startswith("rows-sheet"):
            print(f"{k:22s} {v / 1e6:8.2f}")
    n_sheet_files = sum(1 for k in info["files"] if k.startswith("rows-sheet"))
    if n_sheet_files:
        mb = sum(v for k, v in info["files"].items() if k.startswith("rows-sheet")) / 1e6
        print(f"{'rows-sheetNN.svg':22s} {mb:8.2f}  ({n_sheet_files} files)")
    print(f"{'all files':22s} {sum(info['files'].values()) / 1e6:8.2f}")


#: Runs one command and prints its wall s, CPU s (user + system, all threads) and peak
#: resident memory in bytes (Linux reports ru_maxrss in KiB).
_WRAPPER = (
    "import resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "rc = subprocess.run(sys.argv[1:]).returncode\n"
    "w = time.perf_counter() - t\n"
    "u = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
    "print(rc, w, u.ru_utime + u.ru_stime, u.ru_maxrss * 1024)\n"
)


def _whole_command(width):
    """Time ``design --example motorcycle --width W`` (all default files), fresh process."""
    out = Path(tempfile.mkdtemp(prefix="bench-cmd-")) / f"m{width}"
    cmd = [sys.executable, "-m", "anaglyph_caustics.cli", "design", "--example", "motorcycle",
           "--width", str(width), "-o", str(out), "-q"]
    try:
        res = subprocess.run([sys.executable, "-c", _WRAPPER, *cmd], capture_output=True,
                             text=True, check=True)
        rc, wall, cpu, rss = res.stdout.split()[-4:]
        if int(rc) != 0:
            raise SystemExit(f"the command failed ({rc}): {' '.join(cmd)}")
        run = json.loads((out / "run.json").read_text())
        sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()}
    finally:
        shutil.rmtree(out.parent)
    print(f"\n== whole command, motorcycle {width} px: `anaglyph-caustics design --example "
          f"motorcycle --width {width} -o DIR` (all default files)")
    print(f"wall {float(wall):.2f} s, CPU {float(cpu):.2f} s, peak RSS {int(rss) / 1e9:.2f} GB "
          f"(load average {os.getloadavg()[0]:.2f})")
    print("stages (wall s): " + ", ".join(f"{k} {v:.2f}"
                                           for k, v in run["stage_seconds"].items()))
    print(f"{'file':22s} {'MB':>8s}")
    sheets = {k: v for k, v in sizes.items() if k.startswith("rows-sheet")}
    for k, v in sizes.items():
        if k not in sheets:
            print(f"{k:22s} {v / 1e6:8.2f}")
    if sheets:
        print(f"{'rows-sheetNN.svg':22s} {sum(sheets.values()) / 1e6:8.2f}  ({len(sheets)} files)")
    print(f"{'all files':22s} {sum(sizes.values()) / 1e6:8.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=400, help="image width in pixels")
    ap.add_argument("--repeat", type=int, default=2, help="runs of the files; best is shown")
    ap.add_argument("--synthetic", action="store_true", help="also the random stress lens")
    ap.add_argument("--command", default="", metavar="WIDTHS",
                    help="also the whole design command at these widths, e.g. 400,740")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores; load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    # warm-up: imports and numba caches outside the timings
    write_fabrication_files(synthetic_geometry(2, 5), tempfile.mkdtemp(prefix="bench-fab-"))

    from anaglyph_caustics import design, examples, geometry
    from anaglyph_caustics.parameters import DesignParameters, Setup

    inten, cue = examples.load_example("motorcycle", width=a.width)[:2]
    t0 = _clock()
    des = design.design(inten, cue, DesignParameters(setup=Setup(pixel_size=0.5e-3)))
    d = _since(t0)
    print(f"design of 'motorcycle' {inten.shape[1]} × {inten.shape[0]} px: "
          f"{d[0]:.3f} s (CPU {d[1]:.3f} s)")
    t0 = _clock()
    g = geometry.build_geometry(des, geometry.GeometryParameters())
    build = _since(t0)
    for label, kw in (("default formats", {}), ("all six formats", {"formats": FORMATS})):
        _report(f"designed 'motorcycle' {inten.shape[1]} × {inten.shape[0]} px, {label}", g,
                build, FabricationParameters(sheet_width_mm=1000, sheet_height_mm=600, **kw),
                a.repeat)
    if a.synthetic:
        g = synthetic_geometry(270, 1000, seed=1, width=0.4, margin=0.02)
        _report("synthetic stress lens", g, None,
                FabricationParameters(sheet_width_mm=600, sheet_height_mm=400), a.repeat)
    for w in (int(x) for x in a.command.split(",") if x.strip()):
        _whole_command(w)


if __name__ == "__main__":
    main()
