"""``lens.json`` with its ``lens.npz`` sidecar against the same document all in JSON.

Designs the built-in motorcycle at ``--width`` px (as ``design --example motorcycle``:
the caustic as wide as the 200 mm screen distance), builds the default geometry, then
writes and reads ``lens.json`` both ways and prints wall and CPU seconds and the sizes.
It never passes or fails on time.

    python benchmarks/bench_lens_json.py [--width 740]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from anaglyph_caustics.design import design
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.exchange.lens_json import (
    design_from_dict,
    read_lens_json,
    sidecar_path,
    write_lens_json,
)
from anaglyph_caustics.geometry import GeometryParameters, build_geometry, geometry_from_dict
from anaglyph_caustics.parameters import DesignParameters, Setup


def _timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--width", type=int, default=740)
    args = p.parse_args(argv)
    inten, cue, info = load_example("motorcycle", width=args.width)
    lens = design(inten, cue, DesignParameters(setup=Setup(0.2, 0.2 / inten.shape[1])),
                  cue_kind=info["cue_kind"])
    geo = build_geometry(lens, GeometryParameters())
    n_v = sum(len(r.vertices) for r in geo.rows)
    print(f"lens.json benchmark: motorcycle {inten.shape[1]} × {inten.shape[0]} px, "
          f"{len(geo.rows)} rows, {n_v:,} outline vertices; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    print("layout              write wall / CPU s   read wall / CPU s   lens.json MB  lens.npz MB")
    with tempfile.TemporaryDirectory() as tmp:
        for name, sidecar in (("lens.json + lens.npz", True), ("all in lens.json", False)):
            path = Path(tmp) / name.split()[0].replace("+", "") / "lens.json"
            path.parent.mkdir(exist_ok=True)
            _, ww, wc = _timed(lambda: write_lens_json(path, lens, geo, sidecar=sidecar))  # noqa: B023

            def read():
                d = read_lens_json(path)  # noqa: B023
                return design_from_dict(d), geometry_from_dict(d["geometry"])

            _, rw, rc = _timed(read)
            side = sidecar_path(path)
            npz = side.stat().st_size / 1e6 if side.exists() else 0.0
            print(f"{name:<20} {ww:8.2f} / {wc:6.2f}       {rw:8.2f} / {rc:6.2f}   "
                  f"{path.stat().st_size / 1e6:11.2f}  {npz:11.2f}")


if __name__ == "__main__":
    main()
