"""Fabrication files of a 400-pixel-wide lens: time per format, file sizes, triangles.

Prints figures; never passes or fails on time. Two lenses:

* ``synthetic``: :func:`anaglyph_caustics.exchange.testing.synthetic_geometry` with the
  brief's size, 270 rows of about 2,000-3,000 vertices (random facets, vertical steps and
  zigzag teeth; neighbouring rows unrelated, so their outlines cross everywhere);
* ``designed``: the built-in ``circle`` example designed at 400 × 400 pixels and built by
  :func:`anaglyph_caustics.geometry.build_geometry` (skipped with ``--synthetic-only``).

Usage::

    python benchmarks/bench_fabrication.py [--rows 270] [--pieces 1000] [--synthetic-only]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

from anaglyph_caustics.exchange import FabricationParameters, write_fabrication_files
from anaglyph_caustics.exchange.testing import synthetic_geometry


def _report(name, geometry, build_s, params):
    n_v = sum(len(r.vertices) for r in geometry.rows)
    print(f"\n== {name}: {len(geometry.rows)} rows, {n_v} outline vertices "
          f"({n_v / len(geometry.rows):.0f} per row); geometry built in {build_s:.2f} s")
    folder = tempfile.mkdtemp(prefix="bench-fab-")
    try:
        t = time.perf_counter()
        info = write_fabrication_files(geometry, folder, params=params, timings=True)
        total = time.perf_counter() - t
    finally:
        shutil.rmtree(folder)
    print(f"triangles {info['triangles']}, vertices {info['vertices']}, sheets "
          f"{info['sheets']}, volume {info['volume_m3'] * 1e6:.2f} cm³, mass "
          f"{info['mass_kg'] * 1e3:.1f} g")
    print(f"{'step':10s} {'seconds':>8s}")
    for k, v in info["seconds"].items():
        print(f"{k:10s} {v:8.3f}")
    print(f"{'total':10s} {total:8.3f}")
    print(f"{'file':22s} {'MB':>8s}")
    for k, v in info["files"].items():
        if not k.startswith("rows-sheet"):
            print(f"{k:22s} {v / 1e6:8.2f}")
    n_sheet_files = sum(1 for k in info["files"] if k.startswith("rows-sheet"))
    if n_sheet_files:
        mb = sum(v for k, v in info["files"].items() if k.startswith("rows-sheet")) / 1e6
        print(f"{'rows-sheetNN.svg':22s} {mb:8.2f}  ({n_sheet_files} files)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=270)
    ap.add_argument("--pieces", type=int, default=1000)
    ap.add_argument("--synthetic-only", action="store_true")
    a = ap.parse_args()
    # warm-up: imports (trimesh, ezdxf, shapely) outside the timings
    write_fabrication_files(synthetic_geometry(2, 5), tempfile.mkdtemp(prefix="bench-fab-"))

    t = time.perf_counter()
    g = synthetic_geometry(a.rows, a.pieces, seed=1, width=0.4, margin=0.02)
    _report("synthetic", g, time.perf_counter() - t,
            FabricationParameters(sheet_width_mm=600, sheet_height_mm=400))
    if a.synthetic_only:
        return
    from anaglyph_caustics import design, examples, geometry
    from anaglyph_caustics.parameters import DesignParameters

    inten, cue, info = examples.load_example("circle", width=400)
    des = design.design(inten, cue, DesignParameters(),
                        cue_kind=info.get("cue_kind", "disparity"))
    t = time.perf_counter()
    g = geometry.build_geometry(des, geometry.GeometryParameters())
    # its rows are about 600 mm long: a 1000 × 600 mm sheet
    _report(f"designed 'circle' {inten.shape[1]} × {inten.shape[0]} px", g,
            time.perf_counter() - t,
            FabricationParameters(sheet_width_mm=1000, sheet_height_mm=600))


if __name__ == "__main__":
    main()
