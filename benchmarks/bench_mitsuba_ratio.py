"""Photons per second: our tracer against Mitsuba 3 (llvm_ad_mono) on the same exported lens.

Both trace the same number of photons of one wavelength (λ_red, Mitsuba needs one index
per pass) from the same sun disc over the same top area, with the same cap of 16
surface interactions, through the same lens: ours
through the row outlines (side faces "glued", as the exported union solid), Mitsuba
through the solid from ``exchange.mesh.lens_solid`` with ``scene.ray_intersect`` and the
dielectric BSDF's sampling (see ``testing/mitsuba.py``). Each renderer first
runs a small warm-up pass (numba's cached kernels load, Mitsuba's LLVM kernels compile),
then the timed passes, alternating between the two (``--repeat``, default 3); the best
and the median of each are printed, since other work on the machine slows single runs.
Mitsuba's time excludes loading the scene; ours includes binning onto the screen grid.
Printed, never judged: the target is a ratio of at least 10.

Usage::

    python benchmarks/bench_mitsuba_ratio.py [--example circle] [--width 24]
        [--photons 2000000] [--screen-distance 0.2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np

#: Interactions before a photon counts as stray, the same in both renderers.
MAX_BOUNCES = 16


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", default="circle")
    ap.add_argument("--width", type=int, default=24)
    ap.add_argument("--photons", type=int, default=2_000_000)
    ap.add_argument("--screen-distance", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)

    from anaglyph_caustics import design as D
    from anaglyph_caustics import examples
    from anaglyph_caustics import geometry as G
    from anaglyph_caustics.exchange.mesh import lens_solid
    from anaglyph_caustics.materials import Glasses
    from anaglyph_caustics.parameters import DesignParameters, Setup
    from anaglyph_caustics.simulation.parameters import SUN_DIAMETER, SimulationParameters
    from anaglyph_caustics.simulation.tracer import TraceLens, trace
    from anaglyph_caustics.testing import mitsuba as mc

    inten, cue, _ = examples.load_example(a.example, width=a.width)
    des = D.design(inten, cue, DesignParameters(setup=Setup(screen_distance=a.screen_distance)))
    geo = G.build_geometry(des, G.GeometryParameters())
    t0 = time.perf_counter()
    solid = lens_solid(geo)
    t_mesh = time.perf_counter() - t0
    lam = Glasses().wavelength_red
    mat = des.params.material
    n = float(mat.refractive_index(lam))
    sp = des.params.setup

    def ours(photons):
        p = SimulationParameters(
            photons=photons,
            seed=a.seed,
            sun_diameter=SUN_DIAMETER,
            wavelengths=(lam,),
            side_faces="glued",
            supersample=1,
            max_bounces=MAX_BOUNCES,
        )
        return trace(TraceLens(geo, mat, des.pixel_x, des.pixel_y, sp.pixel_size,
                               sp.pixel_height, sp.screen_distance), p)

    def mitsuba(photons):
        return mc.trace_mitsuba(
            geo,
            n,
            photons=photons,
            seed=a.seed,
            sun_diameter=SUN_DIAMETER,
            mesh=solid,
            max_bounces=MAX_BOUNCES,
        )

    ours(10_000)
    mitsuba(10_000)
    runs_o, runs_m, walls_m = [], [], []
    for _ in range(a.repeat):  # alternate, so that a load change hits both alike
        runs_o.append(ours(a.photons))
        t0 = time.perf_counter()
        runs_m.append(mitsuba(a.photons))
        walls_m.append(time.perf_counter() - t0)
    pps_o = np.array([r.photons_per_second for r in runs_o])
    pps_m = np.array([r.photons_per_second for r in runs_m])
    r_ours, r_mi = runs_o[0], runs_m[0]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}")
    print(
        f"lens: {a.example} {des.shape[1]}x{des.shape[0]} px, z_h = {a.screen_distance} m, "
        f"{len(geo.rows)} rows, {len(solid.faces)} triangles (mesh built in {t_mesh:.2f} s)"
    )
    print(
        f"photons per run: {a.photons:,}, one wavelength {lam * 1e9:.1f} nm (n = {n:.5f}), "
        f"sun disc {math.degrees(SUN_DIAMETER):.3f} deg; {a.repeat} runs each, alternating"
    )
    print(
        f"our tracer:             best {pps_o.max() / 1e6:8.3f}, "
        f"median {np.median(pps_o) / 1e6:8.3f} M photons/s  "
        f"({r_ours.to_screen_direct:,} direct, {r_ours.to_screen_ghost:,} ghost)"
    )
    print(
        f"Mitsuba 3 llvm_ad_mono: best {pps_m.max() / 1e6:8.3f}, "
        f"median {np.median(pps_m) / 1e6:8.3f} M photons/s  "
        f"(tracing only; with scene loading {min(walls_m):.2f} s a run)"
    )
    print(
        f"ratio (ours / Mitsuba): best/best {pps_o.max() / pps_m.max():.1f}x, "
        f"median/median {np.median(pps_o) / np.median(pps_m):.1f}x   (target >= 10x)"
    )
    to_o = r_ours.to_screen_direct + r_ours.to_screen_ghost
    print(
        f"agreement (first run): photons to the screen ours {to_o:,} vs Mitsuba "
        f"{len(r_mi.landing):,} ({(len(r_mi.landing) - to_o) / max(1, to_o) * 100:+.2f} %, "
        f"±{100 / math.sqrt(max(1, to_o)):.2f} % photon noise)"
    )
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
