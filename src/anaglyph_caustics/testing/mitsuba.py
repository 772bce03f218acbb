"""Independent check of the photon tracer with Mitsuba 3 (paper §5 renders with Mitsuba).

Mitsuba 3 has no dispersion, so the solid is rendered once per wavelength with the
``dielectric`` BSDF's ``int_ior = n(λ)`` (and ``ext_ior = 1``, air as in Eqs. 1-2). Its
path tracers cannot render our setting exactly (``ptracer`` cannot connect to an
orthographic camera), so photons are traced by hand with Mitsuba's own geometry and
optics:

1. Photon origins uniformly over the lens top (each row's x-extent × its y range),
   directions uniformly in solid angle within the sun's disc of angular diameter θ_s
   (or parallel, θ_s = 0), travelling towards −z.
2. ``scene.ray_intersect`` against the exported mesh (loaded with ``face_normals: True``
   so that each facet stays planar), then the BSDF's ``sample``: Mitsuba picks reflection
   or refraction with its own unpolarised Fresnel probability, refracts by Snell's law
   and handles total internal reflection. Repeat until the ray leaves the solid.
3. A ray leaving downwards lands on the screen plane z = 0 at ``o + t d`` with
   ``t = −o_z/d_z`` (exact, the ray is straight in air). Rays leaving upwards are
   "returned"; rays still inside after ``max_bounces`` are "stray".
4. A photon refracted exactly twice and never reflected (in at the top, out at the
   bottom, no re-entry) is *direct*; it is labelled by the pixel of the facet it left
   through: the exit point's y
   picks the row, and the nearest segment of that row's outline in (x, z) picks the
   facet (:func:`label_exits`). Ghosts and non-facet exits get label −1.

From the labelled landing points the same moments as the tracer's ``label_moments`` are
accumulated (:func:`label_moments`), so :mod:`anaglyph_caustics.simulation.measure` reads
both renderers alike; :func:`crosscheck` runs both at λ_red and λ_cyan and compares the
per-pixel intensity (Pearson correlation) and disparity (x_cyan − x_red per label, Eq. 3).

Mitsuba is an optional extra (``pip install anaglyph-caustics[mitsuba]``) and is imported
only when these functions run. The LLVM variants need a working libLLVM: Debian's
``libllvm19`` (``DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so``, set here
if it exists and nothing else was set).
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry_types import SEG_FACET

__all__ = [
    "DEFAULT_LIBLLVM",
    "load_mitsuba",
    "extrude_rows",
    "solid_arrays",
    "MitsubaPhotons",
    "trace_mitsuba",
    "label_exits",
    "label_moments",
    "screen_histogram",
    "top_emission_area",
    "crosscheck",
]

#: Debian 12's libLLVM 19 (``apt install libllvm19``); 14/15 fail on Mitsuba's kernels.
DEFAULT_LIBLLVM = "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"


def load_mitsuba(variant: str = "llvm_ad_mono"):
    """Import Mitsuba 3 and set its variant.

    Returns
    -------
    module
        ``mitsuba`` with ``variant`` active.

    Raises
    ------
    InputError
        If mitsuba is not installed or the variant cannot start (no libLLVM).
    """
    if "DRJIT_LIBLLVM_PATH" not in os.environ and Path(DEFAULT_LIBLLVM).exists():
        os.environ["DRJIT_LIBLLVM_PATH"] = DEFAULT_LIBLLVM
    try:
        import mitsuba as mi
    except ImportError as exc:
        raise InputError(
            "Mitsuba 3 is not installed; pip install 'anaglyph-caustics[mitsuba]'"
        ) from exc
    try:
        mi.set_variant(variant)
    except Exception as exc:
        raise InputError(
            f"Mitsuba variant {variant} cannot start ({exc}); install libLLVM 19 "
            f"(apt install libllvm19) and set DRJIT_LIBLLVM_PATH={DEFAULT_LIBLLVM}"
        ) from exc
    return mi


def extrude_rows(geometry):
    """Build a closed triangle mesh of the lens: every row outline extruded over its y range.

    An independent stand-in for the fabrication exporter (``exchange.mesh.lens_solid``):
    rows are separate closed shells (the separate-sheets model), outward normals.

    Parameters
    ----------
    geometry : LensGeometry

    Returns
    -------
    vertices : ndarray of shape (V, 3)
        Metres.
    faces : ndarray of shape (F, 3), int64
        Counter-clockwise seen from outside.
    """
    import manifold3d

    verts, faces = [], []
    base = 0
    for row in geometry.rows:
        p = np.asarray(row.vertices, dtype=float)
        n = len(p)
        if n < 3:
            raise InputError(f"row {row.row} has an outline of {n} vertices; rebuild the geometry")
        if row.area <= 0:
            raise InputError(
                f"row {row.row} outline is not counter-clockwise; rebuild the geometry"
            )
        tri = np.asarray(manifold3d.triangulate([p]), dtype=np.int64)
        v0 = np.column_stack([p[:, 0], np.full(n, row.y_min), p[:, 1]])
        v1 = np.column_stack([p[:, 0], np.full(n, row.y_max), p[:, 1]])
        verts += [v0, v1]
        # a CCW triangle in (x, z) faces -y: keep it on the y_min cap, flip it on y_max
        faces.append(tri + base)
        faces.append(tri[:, ::-1] + base + n)
        i = np.arange(n)
        j = (i + 1) % n
        a, b, c, d = i + base, j + base, j + base + n, i + base + n
        faces.append(np.column_stack([a, c, b]))
        faces.append(np.column_stack([a, d, c]))
        base += 2 * n
    return np.concatenate(verts), np.concatenate(faces).astype(np.int64)


def solid_arrays(geometry, mesh=None):
    """Vertices (m) and faces of the solid to render.

    Parameters
    ----------
    geometry : LensGeometry
    mesh : SolidMesh, trimesh.Trimesh or tuple, optional
        The exported solid (metres); default ``exchange.mesh.lens_solid(geometry)``.

    Returns
    -------
    vertices : ndarray of shape (V, 3)
    faces : ndarray of shape (F, 3)
    source : str
        ``"exchange.mesh.lens_solid"`` or ``"given"``.
    """
    if mesh is None:
        from ..exchange.mesh import lens_solid

        mesh = lens_solid(geometry)
        source = "exchange.mesh.lens_solid"
    else:
        source = "given"
    if isinstance(mesh, tuple):
        v, f = mesh
    else:
        v, f = mesh.vertices, mesh.faces
    return np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64), source


def _write_ply(path, vertices, faces):
    """Binary little-endian PLY (float32 vertices in metres, uint32 triangle indices)."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.ascontiguousarray(faces, dtype="<u4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar uint vertex_indices\nend_header\n"
    )
    rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<u4", (3,))])
    rec["n"] = 3
    rec["i"] = f
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(rec.tobytes())


def _top_spans(geometry):
    """Per row: (x0, x1, y0, y1, z) of the emission rectangle above it.

    The same source as our tracer's: each row's whole x-extent × its y range, at the
    height of the lens top, so that both renderers emit the same photons' distribution.
    """
    z = max([float(geometry.z_top)] + [float(np.max(r.vertices[:, 1])) for r in geometry.rows])
    spans = []
    for row in geometry.rows:
        x = np.asarray(row.vertices)[:, 0]
        spans.append((x.min(), x.max(), row.y_min, row.y_max, z))
    return np.asarray(spans, dtype=float)


def top_emission_area(geometry) -> float:
    """Area photons are emitted over (Σ rows' x-extent × height), m²."""
    s = _top_spans(geometry)
    return float(np.sum((s[:, 1] - s[:, 0]) * (s[:, 3] - s[:, 2])))


@dataclass(frozen=True)
class MitsubaPhotons:
    """Photons traced by Mitsuba through the solid at one wavelength.

    Attributes
    ----------
    landing : ndarray of shape (N, 2)
        (x, y) on the screen z = 0 of the photons that left downwards, metres.
    exit_point : ndarray of shape (N, 3)
        Where each of them left the solid, metres.
    direct : ndarray of shape (N,), bool
        In through the top and straight out through one surface: exactly two refractions,
        no reflection (the tracer's "direct"; light that re-enters the lens is a ghost).
    emitted, returned_up, stray : int
        Photons emitted, leaving upwards, still inside after the last bounce.
    ior : float
        The index used.
    elapsed_s : float
        Wall time of the tracing (scene loading excluded).
    """

    landing: np.ndarray
    exit_point: np.ndarray
    direct: np.ndarray
    emitted: int
    returned_up: int
    stray: int
    ior: float
    elapsed_s: float

    @property
    def photons_per_second(self) -> float:
        """Emitted photons per second of tracing."""
        return self.emitted / self.elapsed_s if self.elapsed_s > 0 else float("nan")


#: Offset of a continued ray from the true hit point, metres (see :func:`trace_mitsuba`).
_SPAWN_OFFSET = 1e-6


def _np3(v):
    """Convert a Mitsuba 3-vector array to an (N, 3) float64 numpy array."""
    return np.column_stack(
        [np.asarray(v.x, dtype=float), np.asarray(v.y, dtype=float), np.asarray(v.z, dtype=float)]
    )


def _emit(geometry, photons, seed, sun_diameter):
    """Origins on the lens top (uniform by area) and directions from the sun disc."""
    spans = _top_spans(geometry)
    area = (spans[:, 1] - spans[:, 0]) * (spans[:, 3] - spans[:, 2])
    rng = np.random.default_rng(seed)
    k = rng.choice(len(spans), size=photons, p=area / area.sum())
    u = rng.random((photons, 4))
    x = spans[k, 0] + u[:, 0] * (spans[k, 1] - spans[k, 0])
    y = spans[k, 2] + u[:, 1] * (spans[k, 3] - spans[k, 2])
    z = spans[k, 4]
    half = 0.5 * float(sun_diameter)
    cos_t = 1.0 - u[:, 2] * (1.0 - math.cos(half))  # uniform in solid angle
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * u[:, 3]
    d = np.column_stack([sin_t * np.cos(phi), sin_t * np.sin(phi), -cos_t])
    p = np.column_stack([x, y, z])
    # start 1 mm above the top plane, aimed so that the ray meets the top exactly at p
    o = p - d * (1e-3 / cos_t)[:, None]
    return o, d


def trace_mitsuba(
    geometry,
    ior: float,
    *,
    photons: int,
    seed: int = 0,
    sun_diameter: float = math.radians(0.533),
    max_bounces: int = 16,
    mesh=None,
    variant: str = "llvm_ad_mono",
) -> MitsubaPhotons:
    """Trace photons from the sun through the solid with Mitsuba 3 at one index.

    Parameters
    ----------
    geometry : LensGeometry
        Gives the lens top (emission area) and ``z_top``.
    ior : float
        Refractive index n(λ) of the lens at the pass's wavelength (outside: 1).
    photons : int
        Photons emitted.
    seed : int
        Seeds the emission (numpy) and Mitsuba's sampler.
    sun_diameter : float
        Angular diameter of the sun, radians (0 = parallel light).
    max_bounces : int
        Surface interactions before a photon counts as stray.
    mesh : SolidMesh, trimesh.Trimesh or (vertices, faces), optional
        The solid (metres); see :func:`solid_arrays`.
    variant : str
        Mitsuba variant.

    Returns
    -------
    MitsubaPhotons
    """
    if not (np.isfinite(ior) and ior > 1.0):
        raise InputError(f"index of refraction must be a number above 1, got {ior!r}")
    if int(photons) < 1:
        raise InputError(f"photon count must be at least 1, got {photons}")
    mi = load_mitsuba(variant)
    import drjit as dr

    v, f, _ = solid_arrays(geometry, mesh)
    with tempfile.TemporaryDirectory() as tmp:
        ply = Path(tmp) / "lens.ply"
        _write_ply(ply, v, f)
        scene = mi.load_dict(
            {
                "type": "scene",
                "lens": {
                    "type": "ply",
                    "filename": str(ply),
                    "face_normals": True,
                    "bsdf": {"type": "dielectric", "int_ior": float(ior), "ext_ior": 1.0},
                },
            }
        )
    n = int(photons)
    o, d = _emit(geometry, n, seed, sun_diameter)
    t0 = time.perf_counter()
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(int(seed), n)
    ctx = mi.BSDFContext(mi.TransportMode.Importance)
    ray = mi.Ray3f(mi.Point3f(o[:, 0], o[:, 1], o[:, 2]), mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))
    active = np.ones(n, dtype=bool)
    reflected = np.zeros(n, dtype=bool)
    hits = np.zeros(n, dtype=np.int64)
    done_down = np.zeros(n, dtype=bool)
    last_p = o.copy()
    exit_p = np.zeros((n, 3))
    exit_d = np.zeros((n, 3))
    returned = 0
    for _ in range(max_bounces + 1):
        act = mi.Bool(active)
        si = scene.ray_intersect(ray, act)
        hit = np.asarray(si.is_valid()) & active
        leaving = active & ~hit
        if leaving.any():
            rd = _np3(ray.d)
            down = leaving & (rd[:, 2] < 0)
            exit_p[down] = last_p[down]
            exit_d[down] = rd[down]
            done_down |= down
            returned += int(np.count_nonzero(leaving & ~(rd[:, 2] < 0)))
        active = hit
        hits += active
        if not active.any():
            break
        act = mi.Bool(active)
        bs, _w = si.bsdf().sample(ctx, si, sampler.next_1d(act), sampler.next_2d(act), act)
        refl = np.asarray(mi.has_flag(bs.sampled_type, mi.BSDFFlags.Reflection))
        reflected |= active & refl
        wo = si.to_world(bs.wo)
        # Mitsuba's spawn_ray offsets the origin by ~1e-4 m (1500 float32 epsilons times
        # the scene scale) along the normal, which would shift the landing points by
        # a tenth of a pixel; instead start 1 µm off the true hit point along the normal,
        # on wo's side. An offset along wo would let rays that graze a surface near a
        # corner (TIR in the zigzag's 90° teeth) skip the neighbouring face.
        side = dr.sign(dr.dot(wo, si.n))
        ray = mi.Ray3f(si.p + si.n * (side * _SPAWN_OFFSET), wo)
        dr.eval(ray)
        last_p = np.where(active[:, None], _np3(si.p), last_p)
    stray = int(np.count_nonzero(active))
    t = -exit_p[done_down, 2] / exit_d[done_down, 2]
    land = exit_p[done_down, :2] + exit_d[done_down, :2] * t[:, None]
    elapsed = time.perf_counter() - t0
    # the first hit is the entry through the top: a photon reflected there goes up (returned)
    return MitsubaPhotons(
        landing=land,
        exit_point=exit_p[done_down],
        direct=(~reflected & (hits == 2))[done_down],
        emitted=n,
        returned_up=returned,
        stray=stray,
        ior=float(ior),
        elapsed_s=elapsed,
    )


def label_exits(geometry, exit_points, *, chunk: int = 4096):
    """Pixel labels of exit points: row by y, facet by the nearest outline segment.

    Parameters
    ----------
    geometry : LensGeometry
    exit_points : ndarray of shape (N, 3)
        Metres.

    Returns
    -------
    rows, cols : ndarray of shape (N,), int
        Image row and column of the facet each point lies on; −1 where the nearest
        segment is not a facet or the point lies outside every row.
    """
    p = np.asarray(exit_points, dtype=float)
    rows = np.full(len(p), -1, dtype=np.int64)
    cols = np.full(len(p), -1, dtype=np.int64)
    for row in geometry.rows:
        sel = np.nonzero((p[:, 1] >= row.y_min) & (p[:, 1] < row.y_max))[0]
        if sel.size == 0:
            continue
        a = np.asarray(row.vertices, dtype=float)
        b = np.roll(a, -1, axis=0)
        ab = b - a
        ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
        for s0 in range(0, sel.size, chunk):
            idx = sel[s0 : s0 + chunk]
            q = p[idx][:, [0, 2]]
            t = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(-1) / ab2[None], 0.0, 1.0)
            c = a[None] + t[..., None] * ab[None]
            dist = np.sum((q[:, None, :] - c) ** 2, axis=-1)
            k = np.argmin(dist, axis=1)
            facet = np.asarray(row.segment_kind)[k] == SEG_FACET
            pix = np.asarray(row.segment_pixel)[k]
            rows[idx[facet]] = row.row
            cols[idx[facet]] = pix[facet]
    return rows, cols


def label_moments(rows, cols, landing, weight, shape) -> np.ndarray:
    """``[Σw, Σw·x, Σw·y, Σw·x²]`` per pixel label, the tracer's ``label_moments`` layout.

    Parameters
    ----------
    rows, cols : ndarray of shape (N,), int
        Labels (−1 = unlabelled, ignored).
    landing : ndarray of shape (N, 2)
        (x, y) on the screen, metres.
    weight : float or ndarray of shape (N,)
        Energy of each photon.
    shape : tuple of int
        ``(H, W)``.

    Returns
    -------
    ndarray of shape (H, W, 4)
    """
    h, w = shape
    ok = (rows >= 0) & (cols >= 0) & (rows < h) & (cols < w)
    flat = rows[ok] * w + cols[ok]
    wt = np.broadcast_to(np.asarray(weight, dtype=float), rows.shape)[ok]
    x, y = landing[ok, 0], landing[ok, 1]
    out = np.zeros((h * w, 4))
    for k, v in enumerate((wt, wt * x, wt * y, wt * x * x)):
        out[:, k] = np.bincount(flat, weights=v, minlength=h * w)
    return out.reshape(h, w, 4)


def screen_histogram(landing, weight, extent, grid_shape) -> np.ndarray:
    """Energy per bin of a screen grid.

    Parameters
    ----------
    landing : ndarray of shape (N, 2)
        Metres.
    weight : float or ndarray of shape (N,)
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the grid, metres.
    grid_shape : tuple of int
        ``(Hs, Ws)``; row 0 at the top (largest y), as images.

    Returns
    -------
    ndarray of shape (Hs, Ws)
    """
    x0, x1, y0, y1 = extent
    hs, ws = grid_shape
    wt = np.broadcast_to(np.asarray(weight, dtype=float), (len(landing),))
    hist, _, _ = np.histogram2d(
        landing[:, 1], landing[:, 0], bins=(hs, ws), range=((y0, y1), (x0, x1)), weights=wt
    )
    return hist[::-1]


def _centroid_x(m, photon_weight):
    """x-centroid and photon count per label from (H, W, 4) moments."""
    sw = m[..., 0]
    x = np.full(sw.shape, np.nan)
    np.divide(m[..., 1], sw, out=x, where=sw > 0)
    return x, sw / photon_weight


def crosscheck(
    lens,
    *,
    wavelengths=None,
    photons: int = 1_000_000,
    seed: int = 0,
    sun_diameter: float = 0.0,
    side_faces: str = "glued",
    max_bounces: int = 16,
    mesh=None,
    min_photons: float = 20.0,
    disparity_range: float | None = None,
    variant: str = "llvm_ad_mono",
) -> dict:
    """Trace one lens with our tracer and with Mitsuba 3 at the same wavelengths; compare.

    For each wavelength λ (default λ_red, λ_cyan of :class:`~anaglyph_caustics.materials.Glasses`)
    both renderers emit ``photons`` photons of that single wavelength (our tracer with
    ``SimulationParameters(wavelengths=(λ,))``, Mitsuba with ``int_ior = n(λ)``) over the same
    top area, land them on the design screen z = 0 and label the direct ones by exit facet.

    Parameters
    ----------
    lens : TraceLens
        The outlines, the material and the design's pixel grid
        (:class:`~anaglyph_caustics.simulation.tracer.TraceLens`, e.g.
        ``TraceLens.from_design(design, geometry)``).
    wavelengths : sequence of float, optional
        Metres; the first is taken as "red" and the last as "cyan" for the disparity.
    photons, seed, sun_diameter, side_faces, max_bounces
        Run settings shared by both renderers (``side_faces="glued"`` matches the exported
        union solid).
    mesh : optional
        The solid Mitsuba renders (default: ``exchange.mesh.lens_solid(geometry)``).
    min_photons : float
        Least photons per label and wavelength, in both renderers, for a disparity.
    disparity_range : float, optional
        Normalisation of the disparity difference, metres (default: max |d| of our tracer
        over the compared labels).

    Returns
    -------
    dict
        ``intensity_correlation`` (per wavelength: Pearson r of the energy per screen pixel),
        ``label_intensity_correlation`` (per wavelength, energy per facet label),
        ``disparity_ours``, ``disparity_mitsuba`` ((H, W) metres, NaN where not compared),
        ``disparity_difference_fraction`` ((H, W)), ``disparity_difference_mean``,
        ``disparity_difference_max`` (fractions of ``disparity_range``), ``compared_pixels``,
        ``photons_per_second_ours``, ``photons_per_second_mitsuba`` (per wavelength),
        ``mesh_source``, ``triangles``, ``counts`` (per renderer and wavelength).
    """
    from ..materials import Glasses
    from ..simulation.measure import pearson
    from ..simulation.parameters import SimulationParameters
    from ..simulation.tracer import trace

    geometry, material = lens.geometry, lens.material
    if wavelengths is None:
        g = Glasses()
        wavelengths = (g.wavelength_red, g.wavelength_cyan)
    wavelengths = tuple(float(w) for w in wavelengths)
    if len(wavelengths) < 2:
        raise InputError("the cross-check needs two wavelengths (red, cyan) for the disparity")
    v, f, source = solid_arrays(geometry, mesh)
    px = np.asarray(lens.pixel_x, dtype=float)
    py = np.asarray(lens.pixel_y, dtype=float)
    shape = (py.size, px.size)
    out = {
        "wavelengths_m": list(wavelengths),
        "mesh_source": source,
        "triangles": int(len(f)),
        "photons": int(photons),
        "intensity_correlation": [],
        "label_intensity_correlation": [],
        "photons_per_second_ours": [],
        "photons_per_second_mitsuba": [],
        "counts": [],
    }
    cx = {}
    for lam in wavelengths:
        n = float(material.refractive_index(lam))
        params = SimulationParameters(
            photons=int(photons),
            seed=int(seed),
            sun_diameter=float(sun_diameter),
            wavelengths=(lam,),
            side_faces=side_faces,
            max_bounces=int(max_bounces),
            supersample=1,
            batch_size=min(int(photons), 2_000_000),
        )
        ours = trace(
            lens,
            params,
        )
        mit = trace_mitsuba(
            geometry,
            n,
            photons=int(photons),
            seed=int(seed),
            sun_diameter=float(sun_diameter),
            max_bounces=int(max_bounces),
            mesh=(v, f),
            variant=variant,
        )
        e = float(ours.energy_per_photon)
        img_ours = np.asarray(ours.images)[0, :, :, 0]
        img_mit = screen_histogram(mit.landing, e, ours.extent, ours.grid_shape)
        d = mit.direct
        rows, cols = label_exits(geometry, mit.exit_point[d])
        m_mit = label_moments(rows, cols, mit.landing[d], e, shape)
        m_ours = np.asarray(ours.label_moments)[0, :, :, 0, :]
        out["intensity_correlation"].append(pearson(img_ours, img_mit))
        out["label_intensity_correlation"].append(pearson(m_ours[..., 0], m_mit[..., 0]))
        out["photons_per_second_ours"].append(float(ours.photons_per_second))
        out["photons_per_second_mitsuba"].append(mit.photons_per_second)
        out["counts"].append(
            {
                "ours": {
                    "to_screen_direct": int(ours.to_screen_direct),
                    "to_screen_ghost": int(ours.to_screen_ghost),
                    "returned_up": int(ours.returned_up),
                },
                "mitsuba": {
                    "to_screen": int(len(mit.landing)),
                    "direct": int(np.count_nonzero(d)),
                    "labelled": int(np.count_nonzero(rows >= 0)),
                    "returned_up": int(mit.returned_up),
                    "stray": int(mit.stray),
                },
            }
        )
        cx[lam] = (_centroid_x(m_ours, e), _centroid_x(m_mit, e))
    (xr_o, nr_o), (xr_m, nr_m) = cx[wavelengths[0]]
    (xc_o, nc_o), (xc_m, nc_m) = cx[wavelengths[-1]]
    ok = (
        (nr_o >= min_photons)
        & (nc_o >= min_photons)
        & (nr_m >= min_photons)
        & (nc_m >= min_photons)
    )
    d_o = np.where(ok, xc_o - xr_o, np.nan)
    d_m = np.where(ok, xc_m - xr_m, np.nan)
    rng = (
        float(disparity_range)
        if disparity_range
        else (float(np.nanmax(np.abs(d_o))) if ok.any() else float("nan"))
    )
    diff = (d_m - d_o) / rng
    out.update(
        {
            "disparity_ours": d_o,
            "disparity_mitsuba": d_m,
            "disparity_range_m": rng,
            "disparity_difference_fraction": diff,
            "disparity_difference_mean": float(np.nanmean(np.abs(diff)))
            if ok.any()
            else float("nan"),
            "disparity_difference_max": float(np.nanmax(np.abs(diff)))
            if ok.any()
            else float("nan"),
            "compared_pixels": int(ok.sum()),
            "labelled_pixels_ours": int(np.count_nonzero(nr_o > 0)),
        }
    )
    return out
