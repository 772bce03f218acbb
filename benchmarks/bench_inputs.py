"""Benchmark of the input sources: stereo matching, scene rendering, and the whole command.

Prints, for the Middlebury motorcycle pair (741 × 500) and the built-in scene at 200 px:
the kernel (``stereo.estimate_disparity``, ``scene.render_scene``) and the whole
``anaglyph-caustics design --stereo`` / ``--scene`` command a user waits for (in a fresh
process, so imports and the numba cache load count), wall and CPU seconds. It never
passes or fails on time.

    python benchmarks/bench_inputs.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _best(fn, repeat):
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    import imageio.v3 as iio
    from skimage import data

    from anaglyph_caustics import scene, stereo

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}")
    left, right, truth = data.stereo_motorcycle()
    res = stereo.estimate_disparity(left, right)  # warm the imports
    w, c = _best(lambda: stereo.estimate_disparity(left, right), args.repeat)
    print(f"stereo.estimate_disparity, motorcycle 741 x 500: {w:.2f} s (CPU {c:.2f} s); "
          f"bad-2.0 {100 * stereo.bad_pixel_rate(res.disparity, truth):.1f} %, Spearman "
          f"{stereo.rank_correlation(res.disparity, truth):.3f}")
    scene.render_scene("shapes", width=64)
    w, c = _best(lambda: scene.render_scene("shapes", width=200), args.repeat)
    print(f"scene.render_scene, built-in shapes at 200 x 150 with shadows: {w:.2f} s "
          f"(CPU {c:.2f} s)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        iio.imwrite(tmp / "L.png", left)
        iio.imwrite(tmp / "R.png", right)
        for label, extra in (("design --stereo L.png R.png --width 200",
                              ["--stereo", str(tmp / "L.png"), str(tmp / "R.png"), "--width",
                               "200"]),
                             ("design --scene shapes --width 200",
                              ["--scene", "shapes", "--width", "200"])):
            cmd = [sys.executable, "-m", "anaglyph_caustics.cli", "design", *extra,
                   "--formats", "none", "-o", str(tmp / "lens"), "--force", "-q"]
            import resource

            t0 = time.perf_counter()
            c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            r = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
            status = "ok" if r.returncode == 0 else f"exit {r.returncode}: {r.stderr.strip()}"
            print(f"whole command `anaglyph-caustics {label} --formats none`: {wall:.2f} s "
                  f"(CPU {cpu:.2f} s; {status})")


if __name__ == "__main__":
    main()
