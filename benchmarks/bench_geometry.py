"""Benchmark of the row outlines (geometry.build_geometry) on a 400-pixel-wide lens.

Builds the motorcycle example at 400 px with ``design.design`` (its suggested setup),
then times ``build_geometry`` for every profile and alignment: the first call (which also
loads the numba cache, or compiles on a fresh checkout) and the best of ``--repeat``
warm calls, wall clock and CPU time of this process (the latter is less sensitive to
other jobs on a shared machine), and ``geometry_to_dict`` + ``json.dumps``. Prints the
figures; never passes or fails on time.

    python benchmarks/bench_geometry.py [--width 400] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from anaglyph_caustics import design as design_mod
from anaglyph_caustics import examples
from anaglyph_caustics.geometry import (
    ALIGNMENTS,
    PROFILES,
    GeometryParameters,
    build_geometry,
    geometry_to_dict,
)
from anaglyph_caustics.parameters import DesignParameters, Setup


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    inten, cue, info = examples.load_example("motorcycle", width=args.width)
    s = info["suggested_setup"]
    params = DesignParameters(setup=Setup(s["screen_distance_m"], s["pixel_size_m"],
                                          s["row_height_m"]))
    t = time.perf_counter()
    design = design_mod.design(inten, cue, params, cue_kind=info["cue_kind"])
    t_design = time.perf_counter() - t
    h, w = design.shape
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, python {platform.python_version()}")
    print(f"motorcycle {w}x{h}, z_h={s['screen_distance_m']} m, p_s={s['pixel_size_m'] * 1e3} mm, "
          f"{int(design.active.sum())} prisms; design.design: {t_design:.3f} s")
    print()
    hdr = (f"{'profile':14s} {'alignment':14s} {'first s':>8s} {'warm s':>7s} {'cpu s':>6s} "
           f"{'vertices':>9s} "
           f"{'sub.err max %':>13s} {'align max %':>11s} {'thick mm':>9s} {'short':>7s} "
           f"{'flat mm':>8s} {'dict s':>7s}")
    print(hdr)
    print("-" * len(hdr))
    for profile in PROFILES:
        for alignment in ALIGNMENTS:
            gp = GeometryParameters(profile=profile, alignment=alignment)
            t = time.perf_counter()
            geo = build_geometry(design, gp)
            first = time.perf_counter() - t
            warm, cpu = [], []
            for _ in range(args.repeat):
                t = time.perf_counter()
                c = time.process_time()
                geo = build_geometry(design, gp)
                cpu.append(time.process_time() - c)
                warm.append(time.perf_counter() - t)
            t = time.perf_counter()
            json.dumps(geometry_to_dict(geo), allow_nan=False)
            t_dict = time.perf_counter() - t
            r = geo.reports
            n_v = sum(len(row.vertices) for row in geo.rows)
            print(f"{profile:14s} {alignment:14s} {first:8.3f} {min(warm):7.3f} {min(cpu):6.3f} "
                  f"{n_v:9d} "
                  f"{100 * r['subdivision_disparity_error']['max']:13.3f} "
                  f"{100 * r['alignment_disparity_change']['max']:11.3f} "
                  f"{r['lens_thickness_m'] * 1e3:9.2f} {r['short_segments']:7d} "
                  f"{r['flat_width_m'] * 1e3:8.1f} {t_dict:7.3f}")
    geo = build_geometry(design, GeometryParameters())
    r = geo.reports
    print()
    print("default (single-curved, common-height):")
    for key in ("subdivision_disparity_error", "focusing_error_m", "landing_error_m",
                "lens_width_m", "lens_depth_m", "lens_thickness_m", "smallest_segment_m",
                "short_segments", "short_segments_by_kind", "narrow_prisms", "flat_segments",
                "flat_width_m", "prisms", "pieces", "max_abs_alpha_rad"):
        print(f"  {key}: {r[key]}")
    print(f"  max |alpha|: {np.degrees(r['max_abs_alpha_rad']):.4f} deg")


if __name__ == "__main__":
    main()
