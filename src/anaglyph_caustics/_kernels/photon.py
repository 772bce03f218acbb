"""The photon loop of the spectral tracer (paper §5): emission, hits, surface events.

Floats and arrays only; the validated interface is
:func:`anaglyph_caustics.simulation.tracer.trace`, which also documents the model. The
kernel's inputs come in four named tuples (:class:`GeometryTables`, :class:`Source`,
:class:`Model`, :class:`Outputs`); numba types a named tuple of arrays and scalars like
separate arguments, so grouping them costs nothing at run time.

The kernel and the set-up and binning kernels around it release the GIL (``nogil``): the
demo writes the fabrication files in a Python thread beside the tracing.

The geometry tables and the hit queries are described in :mod:`.hits`, the random
streams in :mod:`.rng`, the surface events in :mod:`.interface`.

Fast path. For ideal sheets (no fabrication errors, side faces that only fold y) the
kernel traces photons on height-field rows by a fast path that makes the same tests and
draws the same random numbers as its general loop, including a photon that leaves the
row's glass downwards or sideways and meets the same row again from below; it hands a
photon to the general loop as soon as it does anything else (crosses into another row's
slab, comes back down through the top).

Zigzag teeth. The two flanks of a tooth of the light-blocking fill (a chain segment going
down to the right, then one going up: ``seg_tooth`` pairs them) bound, with the top and
the two verticals through the tooth's ends, a convex piece of glass. A straight path
between two points of its boundary crosses nothing else, so three hits need no chain
walk: from the top (a ray entering over the tooth meets the flank below it, if it meets
it at all), from one flank to the other (after a total reflection), and from there to the
top (if it reaches the top within the tooth's span). Each is checked by one segment or
top test, and the photon goes back to the walk when a check fails; the shortcut takes
total reflections only, so it draws no random number. Most of a lens's area is fill, and
most photons take this path (on the motorcycle lens the kernel takes 112–114 ns per
photon with it, 134–137 ns with the walk instead).

Numba's on-disk cache (``cache=True``) is keyed on the source file of the compiled
function only: after editing :mod:`.hits`, :mod:`.interface` or :mod:`.rng`, whose
functions are inlined here, delete ``_kernels/__pycache__`` so that :func:`trace_batch`
is compiled again.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .hits import (
    _FASTMATH,
    _T_EPS,
    _TOOTH_MARGIN,
    _U,
    _bin_of,
    _chain_hit,
    _chain_hit_call,
    _chain_start,
    _chain_start_call,
    _exit_t,
    _find_hit_call,
    _fold,
    _row_of_y,
    _segment_hit,
    _tooth_span,
    point_in_row,
)
from .interface import (
    _fresnel_eta,
    _rotate_xz,
    _surface_event,
    fresnel_unpolarised,
    reflect,
    refract,
)
from .rng import _guided_search, _next, photon_stream

__all__ = [
    "GeometryTables",
    "Source",
    "Model",
    "Outputs",
    "trace_batch",
    "STATUS_DIRECT",
    "STATUS_GHOST",
    "STATUS_RETURNED",
    "STATUS_SIDE",
    "STATUS_STRAY",
]

#: Photon fates (``Outputs.fate`` of :func:`trace_batch`).
STATUS_DIRECT = 0  # to the screens, straight through the top and one facet
STATUS_GHOST = 1  # to the screens after any other path (internal reflection, re-entry...)
STATUS_RETURNED = 2  # left upwards (reflected at the top, returned by the zigzag...)
STATUS_SIDE = 3  # left the glass through a side face (y plane) or flew off horizontally
STATUS_STRAY = 4  # more than max_bounces interactions (or a numerical leak)

_KIND_TOP = 0
_KIND_FACET = 1


class GeometryTables(NamedTuple):
    """The lens's tables for :func:`trace_batch` (built by ``tracer.prepare_geometry``).

    Segments are indexed globally (``s``, M of them), rows sorted by y (``r``, R of
    them); see :mod:`.hits` for the bins and the height-field chains.

    Attributes
    ----------
    seg4 : ndarray of shape (M, 4), float64
        ``(ax, az, ex, ez)``: start point and edge vector of each segment, metres.
    nx, nz : ndarray of shape (M,), float64
        Outward unit normal.
    seg_len : ndarray of shape (M,), float64
        Length, metres.
    seg_kind : ndarray of shape (M,), int8
        Segment kind (``geometry_types.SEG_*``: top 0, facet 1, ...).
    seg_next : ndarray of shape (M,), int64
        Next segment of the same outline.
    vtx_turn, vtx_tlen : ndarray of shape (M,), float64
        Turning angle (radians, > 0 convex) at each segment's start vertex and the
        fillet's tangent length there (metres, 0: not rounded).
    seg_pixel, seg_row_image : ndarray of shape (M,), int32
        Label of a facet: image column (-1: none) and image row.
    seg_tooth : ndarray of shape (M,), int32
        The other flank of the zigzag tooth whose flank is segment s, or -1.
    row_y0, row_y1 : ndarray of shape (R,), float64
        The row's extrusion in y, metres.
    row_xmin, row_xmax, row_zmin, row_zmax : ndarray of shape (R,), float64
        Bounding box of the row's outline, metres.
    row_up, row_down : ndarray of shape (R,), int64
        The touching row above / below in y, or -1.
    row_nb, row_cell0 : ndarray of shape (R,), int64
        Number of x-bins and index of the row's first bin.
    row_x0, row_bw, row_inv_bw : ndarray of shape (R,), float64
        Left edge (m), width (m) and inverse width (1/m) of the row's x-bins.
    row_top_seg : ndarray of shape (R,), int64
        The row's full-width flat top (its first segment), or -1.
    row_hf : ndarray of shape (R,), bool
        Height-field row: a full-width top over a chain that never goes back in x.
    row_end : ndarray of shape (R,), int64
        One past the row's last segment.
    cell_ptr : ndarray of shape (B + 1,), int64
        CSR pointers of the bins' segment lists.
    cell_seg : ndarray of shape (cell_ptr[-1],), int32
        Segments overlapping each bin in x (the flat tops excluded).
    hf_first : ndarray of shape (B,), int64
        Per bin of a height-field row, the first chain segment reaching it.
    blk_z : ndarray of shape (ceil(M / BLOCK), 2), float64
        ``(z_min, z_max)`` of each block of :data:`.hits.BLOCK` segments, metres.
    z_top, z_low : float
        Height of the lens's top and of its lowest point, metres.
    """

    seg4: np.ndarray
    nx: np.ndarray
    nz: np.ndarray
    seg_len: np.ndarray
    seg_kind: np.ndarray
    seg_next: np.ndarray
    vtx_turn: np.ndarray
    vtx_tlen: np.ndarray
    seg_pixel: np.ndarray
    seg_row_image: np.ndarray
    seg_tooth: np.ndarray
    row_y0: np.ndarray
    row_y1: np.ndarray
    row_xmin: np.ndarray
    row_xmax: np.ndarray
    row_zmin: np.ndarray
    row_zmax: np.ndarray
    row_up: np.ndarray
    row_down: np.ndarray
    row_nb: np.ndarray
    row_x0: np.ndarray
    row_bw: np.ndarray
    row_inv_bw: np.ndarray
    row_cell0: np.ndarray
    row_top_seg: np.ndarray
    row_hf: np.ndarray
    row_end: np.ndarray
    cell_ptr: np.ndarray
    cell_seg: np.ndarray
    hf_first: np.ndarray
    blk_z: np.ndarray
    z_top: float
    z_low: float


class Source(NamedTuple):
    """Where, in which direction and at which wavelength photons start.

    Attributes
    ----------
    em_cdf : ndarray of shape (E,), float64
        Cumulative sampled area (area × importance) of the emission cells, m².
    em_guide : ndarray, int64
        Guide table of ``em_cdf`` (:func:`.rng.make_guide`).
    em_row : ndarray of shape (E,), int64
        Row of each cell.
    em_x0 : ndarray of shape (E,), float64
        Left edge of each cell, metres.
    em_inv_h : ndarray of shape (E,), float64
        ``1 / (importance · row height)``, 1/m.
    em_weight : ndarray of shape (E,), float64
        Weight of a photon emitted from the cell.
    cos_sun : float
        Cosine of the sun disc's angular radius.
    sun_tilt : float
        Angle of the sun's centre from the normal, in the x-z plane, radians.
    wl_cdf : ndarray of shape (L,), float64
        Cumulative spectral weight over the wavelength grid.
    wl_guide : ndarray, int64
        Guide table of ``wl_cdf``.
    mono : bool
        Monochromatic wavelengths: photon i gets wavelength ``i mod L`` (no draw).
    qmc_shift : ndarray of shape (5,) or (0,), uint64
        Empty: every random number comes from the photon's stream. Five words: the sun
        direction (2), the wavelength and the Fresnel roulette of the first two surface
        events of the fast path come from a randomly shifted Kronecker sequence over
        the photon index instead (:data:`QMC_STEP`; the shifts, drawn once per run, make
        every photon's five numbers jointly uniform), so that the consecutive photons of
        one emission cell spread evenly over the sun disc and the spectrum, and are
        reflected at the top and at the facet in the proportions R.
    """

    em_cdf: np.ndarray
    em_guide: np.ndarray
    em_row: np.ndarray
    em_x0: np.ndarray
    em_inv_h: np.ndarray
    em_weight: np.ndarray
    cos_sun: float
    sun_tilt: float
    wl_cdf: np.ndarray
    wl_guide: np.ndarray
    mono: bool
    qmc_shift: np.ndarray = np.zeros(0, dtype=np.uint64)


#: Steps of the Kronecker sequence of the sun direction (2), the wavelength (1) and two
#: Fresnel decisions: the R5 sequence's 1/φ₅ᵏ, k = 1 ... 5 (φ₅ ≈ 1.1347241384, the
#: positive root of x⁶ = x + 1; Roberts 2018), as fractions of 2⁶⁴, so that photon i's
#: point is exact integer arithmetic: ``(i · step + shift) mod 2⁶⁴``.
QMC_PHI = 1.1347241384015194
QMC_STEP = np.array([int(2**64 / QMC_PHI**k) & (2**64 - 1) for k in range(1, 6)],
                    dtype=np.uint64)


@njit(cache=True, inline="always")
def _kronecker(index, step, shift):
    """Return the point ``(index · step + shift) / 2⁶⁴`` in [0, 1) (the words wrap)."""
    w = np.uint64(index) * step + shift
    return float(w >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _ideal_event(dx, dy, dz, gx, gz, cg, entering, ng, inv_ng, u):
    """Play :func:`.interface._surface_event` with the roulette's number ``u`` given.

    On an ideal surface: the shading normal is the geometric normal (gx, 0, gz), cg = d·g.
    Returns the new direction and whether the photon was reflected.
    """
    if entering:
        n1, n2, eta = 1.0, ng, inv_ng
    else:
        n1, n2, eta = ng, 1.0, ng
    if cg < 0.0:
        fx, fz, ci = gx, gz, -cg
    else:
        fx, fz, ci = -gx, -gz, cg
    rr, ct = _fresnel_eta(ci, n1, n2, eta)
    if rr < 1.0 and u >= rr:
        ox, oy, oz = refract(dx, dy, dz, fx, 0.0, fz, ci, ct, eta)
        return ox, oy, oz, False
    ox, oy, oz = reflect(dx, dy, dz, fx, 0.0, fz, ci)
    return ox, oy, oz, True


class Model(NamedTuple):
    """The material and the surface model.

    Attributes
    ----------
    n_of_k : ndarray of shape (L,), float64
        Refractive index at each wavelength of the grid.
    max_bounces : int
        Interactions after which a photon counts as stray.
    glued : bool
        Side faces ``"glued"`` (light crosses into the neighbouring row) rather than
        ``"sheet"`` mirrors.
    edge_radius : float
        Fillet radius of convex corners and side-face edges, metres (0: sharp).
    ripple_slope, ripple_k : float
        Facet ripple ``A sin(k y)``: its largest slope ``A k`` and wavenumber ``k`` (1/m).
    """

    n_of_k: np.ndarray
    max_bounces: int
    glued: bool
    edge_radius: float
    ripple_slope: float
    ripple_k: float


class Outputs(NamedTuple):
    """Per-photon results of :func:`trace_batch`, written in place (``count`` rows).

    Attributes
    ----------
    pos : ndarray of shape (count, 3), float64
        Point of the photon's last interaction, metres.
    dirn : ndarray of shape (count, 3), float64
        Its final unit direction.
    wl_index : ndarray of shape (count,), int32
        Its wavelength index.
    fate : ndarray of shape (count,), int8
        Its fate (``STATUS_*``).
    lab_row, lab_col : ndarray of shape (count,), int32
        For a direct photon, the label (image row, column) of the facet it left through;
        -1, -1 otherwise or when that facet has no pixel.
    weight : ndarray of shape (count,), float64
        Its energy in units of the run's energy per photon: 1 for uniform emission, else
        the weight of its emission cell.
    """

    pos: np.ndarray
    dirn: np.ndarray
    wl_index: np.ndarray
    fate: np.ndarray
    lab_row: np.ndarray
    lab_col: np.ndarray
    weight: np.ndarray


@njit(parallel=True, cache=True, fastmath=_FASTMATH, nogil=True)
def trace_batch(first_index, count, total, seed, geometry, source, model, out):
    """Trace ``count`` photons with global indices ``first_index ...`` of ``total``.

    Parameters
    ----------
    first_index, count, total : int
        The batch's first global photon index, its size, and the run's photon count (the
        emission is stratified over ``total``).
    seed : int
        The run's seed (>= 0); photon i's random stream depends on (seed, i) alone.
    geometry : GeometryTables
    source : Source
    model : Model
    out : Outputs
        Written in place: for each photon its last point, direction, wavelength index,
        fate, label and weight.

    Notes
    -----
    See :mod:`anaglyph_caustics.simulation.tracer` for the model; this kernel has no
    allocation inside the photon loop. Photons of an ideal sheet (not ``glued``, no
    ``edge_radius``, no ripple) on a height-field row (``row_hf``) take the fast path
    described in the module docstring; every other photon, and any photon the fast path
    hands over, runs the general loop.
    """
    # the tables as plain locals: the loop below reads them as it read separate arguments
    seg4, nx, nz, seg_len, seg_kind = (geometry.seg4, geometry.nx, geometry.nz,
                                       geometry.seg_len, geometry.seg_kind)
    seg_next, vtx_turn, vtx_tlen = geometry.seg_next, geometry.vtx_turn, geometry.vtx_tlen
    seg_pixel, seg_row_image = geometry.seg_pixel, geometry.seg_row_image
    seg_tooth = geometry.seg_tooth
    row_y0, row_y1 = geometry.row_y0, geometry.row_y1
    row_xmin, row_xmax = geometry.row_xmin, geometry.row_xmax
    row_zmin, row_zmax = geometry.row_zmin, geometry.row_zmax
    row_up, row_down = geometry.row_up, geometry.row_down
    row_nb, row_x0, row_bw = geometry.row_nb, geometry.row_x0, geometry.row_bw
    row_inv_bw, row_cell0 = geometry.row_inv_bw, geometry.row_cell0
    row_top_seg, row_hf, row_end = geometry.row_top_seg, geometry.row_hf, geometry.row_end
    cell_ptr, cell_seg = geometry.cell_ptr, geometry.cell_seg
    hf_first, blk_z = geometry.hf_first, geometry.blk_z
    z_top, z_low = geometry.z_top, geometry.z_low
    em_cdf, em_guide, em_row = source.em_cdf, source.em_guide, source.em_row
    em_x0, em_inv_h, em_weight = source.em_x0, source.em_inv_h, source.em_weight
    cos_sun, sun_tilt = source.cos_sun, source.sun_tilt
    wl_cdf, wl_guide, mono = source.wl_cdf, source.wl_guide, source.mono
    qmc_shift = source.qmc_shift
    qmc = qmc_shift.size == 5
    q_step = QMC_STEP
    n_of_k, max_bounces, glued = model.n_of_k, model.max_bounces, model.glued
    edge_radius, ripple_slope, ripple_k = model.edge_radius, model.ripple_slope, model.ripple_k
    # the outputs one per statement: numba's parfor pass keeps the writes to an array it
    # sees taken from an argument (``a = out.pos``), but drops as dead the writes to one
    # unpacked from a built tuple (``a, b, c, d = out.pos, ...``, as Python compiles
    # four or more targets), whose alias to the argument it does not follow
    out_pos = out.pos
    out_dir = out.dirn
    out_k = out.wl_index
    out_status = out.fate
    out_lab_row = out.lab_row
    out_lab_col = out.lab_col
    out_w = out.weight
    n_rows = row_y0.size
    max_iter = 4 * max_bounces + 2 * n_rows + 16
    round_edges = edge_radius > 0.0
    ideal = not glued and edge_radius == 0.0 and ripple_slope == 0.0
    # per-run constants and small tables, so that the photon loop divides less
    v_scale = em_cdf[-1] / total
    em_gs = em_guide.size / em_cdf[-1]
    n_cells = em_cdf.size
    wl_gs = wl_guide.size / wl_cdf[-1]
    inv_n = 1.0 / n_of_k
    sun_c = 1.0 - cos_sun
    for i in prange(count):
        st = photon_stream(seed, first_index + i)
        # ---- emission: a point of the top area, a direction from the sun disc.
        # Stratified along the emission cells' sampled areas (area × importance) laid end
        # to end: photon i of N lands in the i-th of N equal strips, at a random place in
        # it, so consecutive photons are neighbours on the lens (cache-friendly); within a
        # cell the sampling is uniform, and the cell's weight undoes its importance.
        st, u = _next(st)
        v = (first_index + i + u) * v_scale
        c = _guided_search(em_cdf, em_guide, v, em_gs)
        if c >= n_cells:
            c = n_cells - 1
        r = em_row[c]
        prev_a = em_cdf[c - 1] if c > 0 else 0.0
        x = em_x0[c] + (v - prev_a) * em_inv_h[c]
        if x > row_xmax[r]:
            x = row_xmax[r]
        elif x < row_xmin[r]:
            x = row_xmin[r]
        st, u = _next(st)
        y = row_y0[r] + u * (row_y1[r] - row_y0[r])
        # uniform in solid angle over the cone of half-angle ρ: a point (a, b) uniform
        # in the unit disc (rejection) gives the azimuth and q = a² + b², uniform in
        # [0, 1), gives cos θ = 1 - q (1 - cos ρ)
        if qmc:
            # the same disc point from the sequence: q and the azimuth, in polar form
            q = _kronecker(first_index + i, q_step[0], qmc_shift[0])
            phi = 2.0 * math.pi * _kronecker(first_index + i, q_step[1], qmc_shift[1])
            rq = math.sqrt(q)
            a = rq * math.cos(phi)
            b = rq * math.sin(phi)
        else:
            while True:
                st, u = _next(st)
                a = 2.0 * u - 1.0
                st, u = _next(st)
                b = 2.0 * u - 1.0
                q = a * a + b * b
                if q < 1.0 and q > 0.0:
                    break
        cz = 1.0 - q * sun_c
        # sin θ / √q, as sqrt(1 − cz²)/√q = sqrt((1 − cos ρ)(1 + cz)): no cancellation,
        # one square root and no division
        sz = math.sqrt(sun_c * (1.0 + cz))
        dx = sz * a
        dy = sz * b
        dz = -cz
        if sun_tilt != 0.0:  # the sun's centre off the normal, in the x-z plane (§3.1)
            dx, dz = _rotate_xz(dx, dz, sun_tilt)
            cz = -dz
        if mono:
            k = (first_index + i) % n_of_k.size
        else:
            if qmc:
                u = _kronecker(first_index + i, q_step[2], qmc_shift[2])
            else:
                st, u = _next(st)
            k = _guided_search(wl_cdf, wl_guide, u * wl_cdf[-1], wl_gs)
            if k >= n_of_k.size:
                k = n_of_k.size - 1
        ng = n_of_k[k]
        inv_ng = inv_n[k]
        pending = row_top_seg[r]
        if pending >= 0:
            z = z_top  # the first hit is the row's flat top, at the sampled point
        else:
            h0 = 1e-7  # start just above the top, aimed at the sampled point
            x -= dx * h0 / cz
            y -= dy * h0 / cz
            z = z_top + h0
            if y < row_y0[r] or y > row_y1[r]:
                r = _row_of_y(y, row_y0, row_y1)
        n_int = 0
        reflected = False
        odd = False
        exit_seg = -1
        last = -1
        status = STATUS_STRAY
        general = True
        if ideal and row_hf[r]:
            # ---- fast path: an ideal sheet (no fillets, no ripple, side faces that only
            # fold y) and a height-field row (full-width flat top over a chain z_b(x)).
            # The same events, tests and random numbers as the general loop below,
            # without its bookkeeping: the photon stays in this row while in the glass,
            # y is kept unfolded until it leaves, and hits come from the chain walk.
            general = False
            top = pending
            pending = -1
            ry0 = row_y0[r]
            hgt = row_y1[r] - ry0
            k_lo = top + 1
            k_hi = row_end[r]
            rxmin = row_xmin[r]
            rxmax = row_xmax[r]
            seg = top  # the first hit: the flat top at the sampled point
            t = 0.0
            while True:
                x += t * dx
                z += t * dz
                y += t * dy
                n_int += 1
                if n_int > max_bounces:
                    status = STATUS_STRAY
                    y, dy = _fold(y, dy, ry0, hgt)
                    break
                gx = nx[seg]
                gz = nz[seg]
                cg = dx * gx + dz * gz
                entering = cg < 0.0
                if qmc and n_int <= 2:
                    # the top and (mostly) the facet: the roulette's number from the
                    # sequence, so that a cell's photons split in the proportion R
                    uq = _kronecker(first_index + i, q_step[2 + n_int], qmc_shift[2 + n_int])
                    ox, oy, oz, refl = _ideal_event(dx, dy, dz, gx, gz, cg, entering, ng,
                                                    inv_ng, uq)
                else:
                    ox, oy, oz, refl, st = _surface_event(dx, dy, dz, gx, 0.0, gz, cg, gx,
                                                          gz, entering, ng, inv_ng, st)
                if refl:
                    reflected = True
                elif not entering:
                    exit_seg = seg
                dx = ox
                dy = oy
                dz = oz
                last = seg
                if not (dx * gx + dz * gz < 0.0):
                    # ---- in the air: what the general loop's next step would find
                    y, dy = _fold(y, dy, ry0, hgt)
                    if seg == top:
                        if dz > 0.0 and z >= z_top:
                            status = STATUS_RETURNED  # nothing lies above the top
                        else:
                            general = True
                    elif dz < 0.0 and z <= z_low:
                        status = STATUS_GHOST
                    else:
                        # under the row: down to the screens unless it meets the row
                        # again or first leaves the row's slab sideways; going up or
                        # sideways (out through a step or a steep facet), it meets the
                        # row again or leaves the slab
                        ty = _exit_t(y, dy, ry0, row_y1[r])
                        tmax = min(ty, _exit_t(z, dz, row_zmin[r], row_zmax[r]))
                        kg = _chain_start_call(seg, x, dx, k_lo, k_hi, seg4)
                        s2, _t, _u = _chain_hit_call(kg, k_lo, k_hi, x, z, dx, dz, seg, tmax, seg4,
                                                blk_z, top, z_top, rxmin, rxmax)
                        if s2 >= 0:
                            seg = s2  # back into the glass (a ghost): the loop's event
                            t = _t
                            continue
                        if dz < 0.0 and (ty == math.inf or z + ty * dz <= z_low):
                            status = STATUS_GHOST
                        else:
                            general = True  # into the neighbouring row's slab
                    break
                # ---- inside the glass: the next hit
                p = seg_tooth[seg]
                if p >= 0 and n_int < max_bounces:
                    # a flank of a zigzag tooth (a V of two chain segments): the glass over
                    # the tooth's span is convex (the V's epigraph under the top), so a ray
                    # from this flank that meets the other flank meets it first, and a ray
                    # from there that reaches the top inside the span meets nothing else:
                    # two hits without a chain walk. Total reflection, the only case
                    # taken here, draws no random number.
                    up_ = _U(p)
                    hit, tb, _u = _segment_hit(seg4, up_, x, z, dx, dz, math.inf)
                    if hit:
                        gx = nx[up_]
                        gz = nz[up_]
                        cg = dx * gx + dz * gz
                        if not cg > 0.0 or ng * ng * (1.0 - cg * cg) < 1.0:
                            seg = p  # no total reflection there: the loop's event
                            t = tb
                            continue
                        x += tb * dx
                        z += tb * dz
                        y += tb * dy
                        n_int += 1
                        kr = 2.0 * cg
                        dx = dx - kr * gx
                        dz = dz - kr * gz
                        reflected = True
                        d = min(seg, p)  # the tooth's descending flank
                        last = p
                        seg = p
                        if dz > 0.0:
                            tt = (z_top - z) / dz
                            xh = x + tt * dx
                            lo_, _apex, hi_ = _tooth_span(seg4, d)
                            if (tt > _T_EPS and xh > lo_ + _TOOTH_MARGIN
                                    and xh < hi_ - _TOOTH_MARGIN):
                                seg = top
                                t = tt
                                continue
                if seg == top:
                    kg = hf_first[row_cell0[r] + _bin_of(x, row_x0[r], row_inv_bw[r], row_nb[r])]
                    p = seg_tooth[kg]
                    if p >= 0 and dz < 0.0:
                        # just in from the top over a zigzag tooth (the bin's first
                        # segment's, or the next one's): the flank under x, if the ray
                        # meets it, is the first hit (the same convexity)
                        d = min(kg, p)
                        lo_, apex, hi_ = _tooth_span(seg4, d)
                        if x >= hi_ and d + 3 < k_hi and seg_tooth[d + 2] == d + 3:
                            d += 2
                            lo_, apex, hi_ = _tooth_span(seg4, d)
                        if x > lo_ and x < hi_:
                            f = d if x < apex else d + 1
                            hit, tb, _u = _segment_hit(seg4, _U(f), x, z, dx, dz, math.inf)
                            if hit:
                                seg = f
                                t = tb
                                continue
                else:
                    kg = seg
                kg = _chain_start(kg, x, dx, k_lo, k_hi, seg4)
                seg, t, _u = _chain_hit(kg, k_lo, k_hi, x, z, dx, dz, last, math.inf, seg4,
                                        blk_z, top, z_top, rxmin, rxmax)
                if seg < 0:
                    status = STATUS_STRAY  # numerical leak out of a closed outline
                    y, dy = _fold(y, dy, ry0, hgt)
                    break
        for _ in range(max_iter if general else 0):
            if pending >= 0:
                seg = pending
                pending = -1
                t = 0.0
                us = (x - seg4[seg, 0]) / seg4[seg, 2]
                inside = False
            else:
                # ---- where is the photon?
                inside = False
                if r >= 0 and last >= 0:
                    # the medium follows from the last surface: in glass iff the photon
                    # moves away from it against its outward normal
                    inside = dx * nx[last] + dz * nz[last] < 0.0
                elif r >= 0 and last == -2:
                    inside = True  # entered through a side face or crossed a glued boundary
                if not inside:
                    if dz < 0.0 and z <= z_low:
                        status = STATUS_GHOST
                        break
                    if dz > 0.0 and z >= z_top:
                        status = STATUS_RETURNED
                        break
                    if r < 0:
                        status = STATUS_GHOST if dz < 0.0 else (
                            STATUS_RETURNED if dz > 0.0 else STATUS_SIDE)
                        break
                # ---- how far may we go in this row?
                if inside and not glued:
                    ty = math.inf  # not needed: a miss from inside is a leak
                    tmax = math.inf  # polished side faces: y folds, (x, z) path unchanged
                else:
                    ty = _exit_t(y, dy, row_y0[r], row_y1[r])
                    tmax = ty
                if not inside:
                    tmax = min(tmax, _exit_t(z, dz, row_zmin[r], row_zmax[r]))
                if row_hf[r]:
                    k_lo = row_top_seg[r] + 1
                    k_hi = row_end[r]
                    if last >= k_lo and last < k_hi:
                        kg = last
                    else:
                        kg = hf_first[row_cell0[r] + _bin_of(x, row_x0[r], row_inv_bw[r],
                                                             row_nb[r])]
                    kg = _chain_start_call(kg, x, dx, k_lo, k_hi, seg4)
                    seg, t, us = _chain_hit_call(kg, k_lo, k_hi, x, z, dx, dz,
                                            last if last >= 0 else -1, tmax, seg4, blk_z,
                                            row_top_seg[r], z_top, row_xmin[r], row_xmax[r])
                else:
                    seg, t, us = _find_hit_call(r, x, z, dx, dz, last if last >= 0 else -1, tmax,
                                           row_nb, row_x0, row_bw, row_inv_bw, row_cell0,
                                           cell_ptr, cell_seg,
                                           seg4, row_top_seg, z_top, row_xmin, row_xmax)
                if seg < 0:
                    # ---- nothing hit before leaving the row's slab
                    if inside and not glued:
                        status = STATUS_STRAY  # numerical leak out of a closed outline
                        break
                    if ty == math.inf:
                        if inside:
                            status = STATUS_STRAY
                        elif dz < 0.0:
                            status = STATUS_GHOST
                        elif dz > 0.0:
                            status = STATUS_RETURNED
                        else:
                            status = STATUS_SIDE
                        break
                    zn = z + ty * dz
                    if not inside and ((dz < 0.0 and zn <= z_low) or (dz > 0.0 and zn >= z_top)):
                        status = STATUS_GHOST if dz < 0.0 else STATUS_RETURNED
                        break
                    x += ty * dx
                    z = zn
                    y = row_y1[r] if dy > 0.0 else row_y0[r]
                    r2 = row_up[r] if dy > 0.0 else row_down[r]
                    in2 = False
                    if r2 >= 0:
                        in2 = point_in_row(r2, x, z, row_nb, row_x0, row_inv_bw, row_cell0,
                                           row_xmin, row_xmax, cell_ptr, cell_seg, seg4,
                                           row_top_seg, z_top)
                    if inside and in2:
                        r = r2  # glued: straight on into the neighbouring row
                        last = -2
                        continue
                    if not inside and not in2:
                        r = r2  # air to air (r2 may be -1: beyond the stack)
                        last = -1
                        if r < 0:
                            status = STATUS_GHOST if dz < 0.0 else (
                                STATUS_RETURNED if dz > 0.0 else STATUS_SIDE)
                            break
                        continue
                    # a side face (normal ±y) between glass and air. From inside, a
                    # reflection (nearly always total, |d_y| is small in glass) leaves the
                    # (x, z) path unchanged, as the sheet model's mirror: not counted.
                    if not inside:
                        n_int += 1
                        odd = True
                        if n_int > max_bounces:
                            status = STATUS_STRAY
                            break
                    ci = abs(dy)
                    fy = -1.0 if dy > 0.0 else 1.0
                    if inside:
                        rr, ct = fresnel_unpolarised(ci, ng, 1.0)
                        eta = ng
                    else:
                        rr, ct = fresnel_unpolarised(ci, 1.0, ng)
                        eta = 1.0 / ng
                    st, u = _next(st)
                    if u < rr:
                        dy = -dy  # reflected: stay in the same row and medium
                        last = -2 if inside else -1
                    else:
                        dx, dy, dz = refract(dx, dy, dz, 0.0, fy, 0.0, ci, ct, eta)
                        if inside:
                            status = STATUS_SIDE
                            break
                        r = r2
                        last = -2
                    continue
            # ---- a surface hit
            x += t * dx
            z += t * dz
            y += t * dy
            if inside and not glued:
                hgt = row_y1[r] - row_y0[r]
                v = (y - row_y0[r]) / hgt
                fl = math.floor(v)
                y = row_y0[r] + (v - fl) * hgt
                if int(fl) & 1:
                    y = row_y1[r] - (v - fl) * hgt
                    dy = -dy
            n_int += 1
            if n_int > max_bounces:
                status = STATUS_STRAY
                break
            gx = nx[seg]
            gz = nz[seg]
            cg = dx * gx + dz * gz
            entering = cg < 0.0  # coming from outside the outline
            # shading normal: geometric, bent by rounded edges and ripple
            sx = gx
            sy = 0.0
            sz_ = gz
            kind = seg_kind[seg]
            if round_edges and kind != _KIND_TOP:
                s0 = us * seg_len[seg]
                s1 = seg_len[seg] - s0
                phi = 0.0
                lt = vtx_tlen[seg]
                if lt > 0.0 and s0 < lt:
                    phi -= 0.5 * vtx_turn[seg] * (1.0 - s0 / lt)
                nxt = seg_next[seg]
                lt = vtx_tlen[nxt]
                if lt > 0.0 and s1 < lt:
                    phi += 0.5 * vtx_turn[nxt] * (1.0 - s1 / lt)
                if phi != 0.0:
                    sx, sz_ = _rotate_xz(sx, sz_, phi)
                dlo = y - row_y0[r]
                dhi = row_y1[r] - y
                if dlo < edge_radius or dhi < edge_radius:
                    if dlo < dhi:
                        psi = -0.5 * math.pi * (1.0 - dlo / edge_radius)
                    else:
                        psi = 0.5 * math.pi * (1.0 - dhi / edge_radius)
                    cp = math.cos(psi)
                    sx *= cp
                    sz_ *= cp
                    sy = math.sin(psi)
            if ripple_slope > 0.0 and kind == _KIND_FACET:
                sy += ripple_slope * math.cos(ripple_k * y)
            bent = not (sy == 0.0 and sx == gx and sz_ == gz)
            if not bent:
                cs = cg  # not bent: the geometric normal, already of unit length
            else:
                nn = math.sqrt(sx * sx + sy * sy + sz_ * sz_)
                sx /= nn
                sy /= nn
                sz_ /= nn
                cs = dx * sx + dy * sy + dz * sz_
            if (cs < 0.0) != entering or cs == 0.0:
                sx = gx  # the bent normal faces the wrong way: use the geometric one
                sy = 0.0
                sz_ = gz
                cs = cg
            ox, oy, oz, refl, st = _surface_event(dx, dy, dz, sx, sy, sz_, cs, gx, gz,
                                                  entering, ng, inv_ng, st)
            if refl:
                reflected = True
            elif not entering:
                exit_seg = seg
            if bent:
                nrm = math.sqrt(ox * ox + oy * oy + oz * oz)
                dx = ox / nrm
                dy = oy / nrm
                dz = oz / nrm
            else:
                # reflection and refraction of a unit vector about a unit normal give a
                # unit vector (|t|² = η² sin²θ_i + cos²θ_t = 1): only rounding drifts,
                # ~1e-16 per event, removed when the photon is recorded
                dx = ox
                dy = oy
                dz = oz
            last = seg
        # ---- record
        out_pos[i, 0] = x
        out_pos[i, 1] = y
        out_pos[i, 2] = z
        nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
        out_dir[i, 0] = dx / nrm
        out_dir[i, 1] = dy / nrm
        out_dir[i, 2] = dz / nrm
        out_k[i] = k
        out_w[i] = em_weight[c]
        lab_r = -1
        lab_c = -1
        if status == STATUS_GHOST:
            if (n_int == 2 and not reflected and not odd and exit_seg >= 0
                    and seg_kind[exit_seg] == _KIND_FACET):
                status = STATUS_DIRECT
                lab_c = seg_pixel[exit_seg]
                if lab_c >= 0:
                    lab_r = seg_row_image[exit_seg]
                else:
                    lab_c = -1
        out_lab_row[i] = lab_r
        out_lab_col[i] = lab_c
        out_status[i] = status
