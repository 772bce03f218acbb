"""Benchmark of the as-fabricated outline (geometry.as_fabricated) on a 400-pixel lens.

Designs the motorcycle example at ``--width`` px (its suggested setup, as the ``design``
command does), builds its rows with the laser's minimum feature, then times
``as_fabricated(geometry, get_process(PROCESS))``: the first call (loads the numba cache,
or compiles on a fresh checkout) and the best of ``--repeat`` warm calls, wall clock and
CPU time of this process, plus the kernel's share (the two disc rolls) from the report.
Prints the figures and the outline report; never passes or fails on time.

    python benchmarks/bench_fabricated.py [--width 400] [--process laser] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from anaglyph_caustics import design as design_mod
from anaglyph_caustics import examples
from anaglyph_caustics.geometry import GeometryParameters, as_fabricated, build_geometry
from anaglyph_caustics.inputs import example_parameters
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.process import get_process


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=400)
    ap.add_argument("--process", default="laser")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    proc = get_process(args.process)
    inten, cue, info = examples.load_example("motorcycle", width=args.width)
    params = example_parameters(DesignParameters(), inten)
    des = design_mod.design(inten, cue, params, cue_kind=info.get("cue_kind", "disparity"))
    geom = build_geometry(des, GeometryParameters(min_feature=max(proc.min_feature, 0.0)))
    n_in = sum(len(r.vertices) for r in geom.rows)

    def timed():
        w, c = time.perf_counter(), time.process_time()
        fab = as_fabricated(geom, proc)
        return time.perf_counter() - w, time.process_time() - c, fab

    first, _, fab = timed()
    runs = [timed() for _ in range(args.repeat)]
    wall = min(r[0] for r in runs)
    cpu = min(r[1] for r in runs)
    rep = fab.reports["as_fabricated"]
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    print(f"motorcycle {des.shape[1]} x {des.shape[0]} px, process {proc.name} "
          f"(tool {proc.tool_radius * 1e3:g} mm, edge {proc.edge_radius * 1e3:g} mm), "
          f"{n_in} designed segments -> {rep['segments_fabricated']}")
    print(f"as_fabricated: first call {first:.2f} s, warm best of {args.repeat}: "
          f"{wall:.2f} s wall, {cpu:.2f} s CPU (numba threads count in CPU time)")
    print(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
