"""Benchmark of the design core: numba compile, full design, relax_again, a large image.

Prints figures; never passes or fails on time. Run::

    python benchmarks/bench_design.py            # all four figures
    python benchmarks/bench_design.py --quick    # skip the 1000 × 750 image

(a) numba's cold compile of the design kernels, with an empty cache (NUMBA_CACHE_DIR set to
    a temporary folder, in a fresh process), and the load time from that cache;
(b) the full warm design of the 400-px-wide motorcycle example (targets + initial prisms
    + relaxation + errors), target ≤ 1 s;
(c) ``relax_again`` with another S and another ω^l at 400 px, target ≤ 200 ms;
(d) a 1000 × 750 image (the motorcycle upsampled), in a fresh process: wall time of the
    design and peak memory (``resource.getrusage`` maxrss), targets ≤ 10 s and ≤ 2 GiB.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD_COMPILE = r"""
import time, json
t0 = time.perf_counter()
import numpy as np
from anaglyph_caustics import design as dz
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.design import StoredTargets
t1 = time.perf_counter()
rng = np.random.default_rng(0)
I = rng.uniform(0.2, 1, (4, 12)); D = rng.uniform(-1, 1, (4, 12)) * 3e-3
for mode in ("anaglyph", "parallax", "blend"):
    dz.design_from_targets(StoredTargets(I, D, D * 100), DesignParameters(mode=mode))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_design_s": t2 - t1}))
"""

CHILD_LARGE = r"""
import json, resource, time
import numpy as np
import skimage.transform
from anaglyph_caustics import design as dz, examples
from anaglyph_caustics.parameters import DesignParameters, Setup
I, cue, info = examples.load_example("motorcycle")          # native width
I = np.clip(skimage.transform.resize(I, (750, 1000), order=1), 0, 1)
cue = skimage.transform.resize(cue, (750, 1000), order=1)
p_s = 0.2 / 1000
params = DesignParameters(setup=Setup(0.2, p_s, p_s))
dz.design(I[:8, :40], cue[:8, :40], params, cue_kind=info["cue_kind"])  # load the kernels
t0 = time.perf_counter()
des = dz.design(I, cue, params, cue_kind=info["cue_kind"])
t1 = time.perf_counter()
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"design_s": t1 - t0, "peak_rss_bytes": peak,
                  "iterations": int(len(des.history.overlaps) - 1),
                  "initial_overlaps": int(des.history.overlaps[0]),
                  "forced_rows": int(des.history.forced_rows)}))
"""


def _child(code, env=None):
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_compile():
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold = _child(CHILD_COMPILE, env)
        warm = _child(CHILD_COMPILE, env)
    print(
        f"(a) numba cold compile (empty cache): first design {cold['first_design_s']:.1f} s "
        f"(import {cold['import_s']:.1f} s)"
    )
    print(
        f"    from the cache in a new process:  first design {warm['first_design_s']:.2f} s "
        f"(import {warm['import_s']:.1f} s)"
    )


def _best(fn, repeat):
    """Best and median wall time, and the CPU time of the best run (all threads)."""
    ts = []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        out = fn()
        ts.append((time.perf_counter() - t0, time.process_time() - c0))
    ts.sort()
    return ts[0][0], ts[len(ts) // 2][0], ts[0][1], out


def bench_400(repeat):
    from anaglyph_caustics import design as dz
    from anaglyph_caustics import examples
    from anaglyph_caustics.parameters import DesignParameters, Setup

    inten, cue, info = examples.load_example("motorcycle", width=400)
    s = info["suggested_setup"]
    params = DesignParameters(
        setup=Setup(s["screen_distance_m"], s["pixel_size_m"], s["row_height_m"])
    )
    des = dz.design(inten, cue, params, cue_kind=info["cue_kind"])  # warm-up
    best, med, cpu, des = _best(
        lambda: dz.design(inten, cue, params, cue_kind=info["cue_kind"]), repeat
    )
    h = des.history
    act = des.active
    print(
        f"(b) full design, motorcycle {inten.shape[1]} × {inten.shape[0]} px (pixel "
        f"{s['pixel_size_m'] * 1e3:.2f} mm, z_h {s['screen_distance_m'] * 1e3:.0f} mm): "
        f"best {best * 1e3:.0f} ms (CPU {cpu * 1e3:.0f} ms), median {med * 1e3:.0f} ms of "
        f"{repeat}  [target <= 1000 ms]"
    )
    print(
        f"    {int(h.overlaps[0])} initial overlaps, {len(h.overlaps) - 1} iterations, "
        f"mean |e_i| {abs(des.intensity_error[act]).mean():.4f}, "
        f"mean |e_d| {abs(des.disparity_error[act]).mean():.5f}"
    )
    dz.relax_again(des, overall_intensity=1.5, error_balance=0.8)  # warm-up
    best, med, cpu, again = _best(
        lambda: dz.relax_again(des, overall_intensity=1.5, error_balance=0.8), repeat
    )
    print(
        f"(c) relax_again (S 1 -> 1.5, omega 0.9 -> 0.8) at 400 px: best {best * 1e3:.0f} ms "
        f"(CPU {cpu * 1e3:.0f} ms), median {med * 1e3:.0f} ms of {repeat}  [target <= 200 ms]; "
        f"{len(again.history.overlaps) - 1} iterations"
    )
    # the step rule: the paper's literal max against the cap
    lit = dz.design_from_targets(_targets_of(des), params.replace(step_cap=1e9))
    for name, d in (("cap 0.48 px", des), ("literal max", lit)):
        a = d.active
        print(
            f"    step {name:12s}: {len(d.history.overlaps) - 1:3d} iterations, mean |e_i| "
            f"{abs(d.intensity_error[a]).mean():.4f}, "
            f"mean |e_d| {abs(d.disparity_error[a]).mean():.5f}"
        )


def _targets_of(des):
    from anaglyph_caustics.design import StoredTargets

    return StoredTargets(
        des.target_intensity, des.target_disparity, des.target_parallax, dict(des.disparity_scale)
    )


def bench_large():
    r = _child(CHILD_LARGE)
    print(
        f"(d) 1000 × 750 image (motorcycle upsampled, pixel 0.20 mm): design "
        f"{r['design_s']:.2f} s [target <= 10 s], peak memory "
        f"{r['peak_rss_bytes'] / 2**30:.2f} GiB (maxrss of the whole process) [target <= 2 GiB]; "
        f"{r['initial_overlaps']} initial overlaps, {r['iterations']} iterations, "
        f"{r['forced_rows']} forced rows"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1000 × 750 image")
    ap.add_argument("--repeat", type=int, default=7, help="timed repetitions (default 7)")
    args = ap.parse_args(argv)
    import numba

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"numba {numba.__version__}, {numba.get_num_threads()} threads, {os.cpu_count()} CPUs, "
        f"load average {load:.1f} (timings are only meaningful on an idle machine)"
    )
    bench_compile()
    bench_400(args.repeat)
    if not args.quick:
        bench_large()


if __name__ == "__main__":
    main()
