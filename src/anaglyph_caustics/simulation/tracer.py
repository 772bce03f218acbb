"""Multi-spectral photon tracing of a lens's caustic (paper §5).

The model (details and units in ``docs/simulation.md``):

* **Sun.** Photons start just above the flat top, uniformly over the lens's top area (the
  union of every row's x-extent × y-extent), with directions uniform in solid angle over
  a disc of angular diameter ``sun_diameter`` around −z (0: parallel light), and a
  wavelength drawn from the chosen spectrum on a 1-nm grid over ``wavelength_range`` by
  inverse CDF (photons carry equal energy, so their number per nanometre follows the
  spectral power), or split equally among monochromatic ``wavelengths``. With
  ``fill_weight < 1`` the emission is importance-sampled (:func:`emission_cells`: every
  pixel's facets get the same expected photons, the fill few) and the sun direction,
  the wavelength and the first two Fresnel decisions come from a randomly shifted
  Kronecker sequence over the photon index (:func:`_qmc_shift`); both unbiased.
* **Material.** n(λ) = ``material.refractive_index(λ, check=False)`` on that grid; the
  PMMA formula is valid from 404.7 nm, so 400-404.7 nm is a slight extrapolation of the
  Sellmeier formula (smooth, ≈ 1e-4 in n).
* **Geometry.** Each row is its outline extruded along y; the (x, z) path is traced
  exactly against the outline, the full 3-D direction enters Snell's law and the Fresnel
  equations (normals lie in the x-z plane). Side faces (y planes): ``"sheet"`` — a
  perfect mirror for the y-component (total internal reflection at the polished faces of
  separate sheets; in glass |d_y| ≤ sin(0.27°)/n, far beyond the critical angle), which
  leaves the (x, z) path unchanged; ``"glued"`` — light in glass passes into the
  neighbouring row where its outline continues, and meets a glass-air side face with
  Snell and Fresnel where it does not.
* **Surfaces.** Snell's law in vector form, the exact unpolarised Fresnel reflectance
  ``R = (r_s² + r_p²)/2`` (Born & Wolf §1.5.2), total internal reflection; reflect or
  refract is chosen by Russian roulette (weight stays 1), at most ``max_bounces``
  interactions. Light in air below the lens may hit it again (re-entry) and is traced.
* **Screens.** Planes ``z = z_h − s`` for each lens-to-screen distance ``s``; rays are
  straight after the last interaction, so every photon is intersected with all screens.
* **Fabrication errors** (Fig. 12, bump mapping as in the paper): rounded convex
  corners of radius ``edge_radius`` in the outline (within the fillet's tangent length
  ``r tan(θ/2)`` of a corner of turning angle θ the normal turns linearly towards the
  neighbouring segment's, reaching the bisector at the corner) and along the edges at the
  row's side faces (within ``r`` of y = y0, y1 the normal tilts linearly up to 90°
  towards ±y); a sinusoidal ripple ``h(y) = A sin(2π y/P)`` on facets, whose normal gets
  the y-slope ``A 2π/P cos(2π y/P)``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._kernels import binning as _kb
from .._kernels import hits as _kh
from .._kernels import photon as _k
from .._kernels import rng as _kr
from .._kernels import trace_setup as _ks
from ..errors import InputError
from ..geometry_types import SEG_FACET, SEG_TOP, SEG_ZIGZAG, LensGeometry
from .parameters import SimulationParameters, select_outline
from .spectra import (
    DEFAULT_FILTER_CYAN,
    DEFAULT_FILTER_RED,
    cie_cmfs,
    solar_irradiance,
    solar_spectrum,
)

__all__ = [
    "TraceResult",
    "TraceLens",
    "trace",
    "as_trace_lens",
    "wavelength_grid",
    "default_channels",
    "prepare_geometry",
    "DEFAULT_CHANNEL_NAMES",
    "LABEL_WEIGHT_NAMES",
    "MARGIN_PIXELS",
]

#: Names of the default channels (see :func:`default_channels`).
DEFAULT_CHANNEL_NAMES = ("energy", "X", "Y", "Z", "red", "cyan")
#: Weights of the label moments: energy, energy behind the red and the cyan filter.
LABEL_WEIGHT_NAMES = ("energy", "red", "cyan")
#: Screen-grid margin around the image on each side, pixels.
MARGIN_PIXELS = 4


@dataclass(frozen=True)
class TraceResult:
    """What a trace produced.

    Attributes
    ----------
    screen_distances : ndarray of shape (S,)
        Lens-to-screen distances s, metres.
    screen_z : ndarray of shape (S,)
        Height of each screen plane, ``z_h - s``, metres.
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the screen grid, metres: the image area plus
        :data:`MARGIN_PIXELS` pixels on each side, and in x as many more as the image
        spreads sideways on the screen farthest from the design distance (the largest
        facet deviation times the largest |s - z_h|), so that every screen's image is
        whole. Grid row 0 is at the top (y1), column 0 on the left (x0), as in the image.
    grid_shape : tuple of int
        ``(Hs, Ws) = ((H + 2 margin) · supersample, (W + 2 margin_x) · supersample)``.
    bin_size : tuple of float
        ``(dx, dy)`` of one screen bin, metres.
    images : ndarray of shape (S, Hs, Ws, C)
        Energy per bin, W, weighted by the channel table: a photon of wavelength grid
        index k adds ``energy_per_photon · channels[c, k]`` to channel c.
    channel_names : tuple of str
        C names (default :data:`DEFAULT_CHANNEL_NAMES`: energy, CIE X, Y, Z, energy
        behind the red filter, behind the cyan filter).
    channels : ndarray of shape (C, L)
        The channel weight table used.
    wavelength_grid : ndarray of shape (L,)
        Wavelengths photons carry, metres.
    refractive_index : ndarray of shape (L,)
        n of the material at those wavelengths.
    label_moments : ndarray of shape (S, H, W, 3, 4)
        Direct photons (top → one facet → screen, no reflection) labelled by the pixel
        (image row, column) of the facet they left through (facets whose
        ``segment_pixel`` is -1 give unlabelled direct photons), for the weights
        :data:`LABEL_WEIGHT_NAMES`: ``[Σw, Σw·x, Σw·y, Σw·x²]`` (W, W·m, W·m, W·m²) with
        (x, y) the landing point on each screen. Accumulated once for all screens: a
        photon lands at ``(A + z_s B)`` on the screen at height z_s, so eight sums per
        label (of A, B and their products, :func:`~anaglyph_caustics._kernels.binning.deposit`)
        give every screen's moments exactly (up to rounding).
    emitted, to_screen_direct, to_screen_ghost, returned_up, lost_side, stray_max_bounces : int
        Photon counts; ``emitted`` is exactly the sum of the other five.
    weighted_fates : dict of str to float
        The same fates (keys as the counts' names) as sums of photon weights: the
        unbiased number of photons of uniform emission that would have had each fate.
        Equal to the counts for uniform emission (``fill_weight = 1``).
    facet_weight : float
        The smallest weight of a photon (1 for uniform emission), that of the pixel
        whose facets get the most photons.
    pixel_weight : ndarray of shape (H, W)
        Weight of the photons emitted over each pixel's facets (their mean over its
        facets' areas where they lie in cells of different weights; 1 for uniform
        emission; the fill's weight where a pixel has no facet): a direct photon
        labelled (row, column) carries ``pixel_weight[row, column] · energy_per_photon``,
        what a photon's worth means for that pixel's photon counts.
    energy_per_photon : float
        W per photon: ``irradiance · top_area / emitted``.
    irradiance : float
        W/m²: the ASTM G173 direct + circumsolar irradiance integrated over
        ``params.wavelength_range`` (≈ 376 W/m² for 400-700 nm, ≈ 468 W/m² for
        380-780 nm), used for every spectrum so that runs compare.
    top_area : float
        m², the area photons were emitted over.
    params : SimulationParameters
    elapsed_s : float
        Wall time of the trace (tracing + binning), seconds.
    photons_per_second : float
    """

    screen_distances: np.ndarray
    screen_z: np.ndarray
    extent: tuple
    grid_shape: tuple
    bin_size: tuple
    images: np.ndarray
    channel_names: tuple
    channels: np.ndarray
    wavelength_grid: np.ndarray
    refractive_index: np.ndarray
    label_moments: np.ndarray
    emitted: int
    to_screen_direct: int
    to_screen_ghost: int
    returned_up: int
    lost_side: int
    stray_max_bounces: int
    weighted_fates: dict
    facet_weight: float
    pixel_weight: np.ndarray
    energy_per_photon: float
    irradiance: float
    top_area: float
    params: SimulationParameters
    elapsed_s: float
    photons_per_second: float

    @property
    def to_screen(self) -> int:
        """Photons that reached the screens (direct + ghost)."""
        return self.to_screen_direct + self.to_screen_ghost

    def counts(self) -> dict:
        """Photon counts and fractions, JSON-ready."""
        n = self.emitted
        d = {
            "emitted": n,
            "to_screen_direct": self.to_screen_direct,
            "to_screen_ghost": self.to_screen_ghost,
            "returned_up": self.returned_up,
            "lost_side": self.lost_side,
            "stray_max_bounces": self.stray_max_bounces,
        }
        d["throughput"] = self.to_screen / n
        d["ghost_fraction"] = self.to_screen_ghost / n
        d["stray_fraction"] = (self.stray_max_bounces + self.lost_side) / n
        d["energy_per_photon_W"] = self.energy_per_photon
        d["irradiance_W_m2"] = self.irradiance
        d["top_area_m2"] = self.top_area
        d["elapsed_s"] = self.elapsed_s
        d["photons_per_second"] = self.photons_per_second
        return d


def wavelength_grid(params: SimulationParameters) -> np.ndarray:
    """Return the wavelengths photons carry, metres, shape (L,).

    The monochromatic ``params.wavelengths`` if given, else a 1-nm grid from
    ``wavelength_range[0]`` to ``wavelength_range[1]`` (both included when whole nm).
    """
    if params.wavelengths is not None:
        return np.asarray(params.wavelengths, dtype=float)
    lo, hi = params.wavelength_range
    nm0 = math.ceil(lo * 1e9 - 1e-6)
    nm1 = math.floor(hi * 1e9 + 1e-6)
    if nm1 < nm0:
        raise InputError(f"wavelength range {lo}-{hi} m holds no whole nanometre; widen it")
    return np.arange(nm0, nm1 + 1, dtype=float) * 1e-9


def default_channels(params: SimulationParameters, grid) -> tuple[tuple, np.ndarray]:
    """Default channel table over ``grid``: energy, CIE X, Y, Z, red- and cyan-filtered.

    Returns
    -------
    names : tuple of str
        :data:`DEFAULT_CHANNEL_NAMES`.
    table : ndarray of shape (6, L)
        1, x̄, ȳ, z̄ (CIE 1931 2°), T_red, T_cyan at each wavelength.
    """
    grid = np.asarray(grid, dtype=float)
    red = params.filter_red or DEFAULT_FILTER_RED
    cyan = params.filter_cyan or DEFAULT_FILTER_CYAN
    cm = cie_cmfs(grid)
    table = np.stack([np.ones_like(grid), cm[:, 0], cm[:, 1], cm[:, 2], red(grid), cyan(grid)])
    return DEFAULT_CHANNEL_NAMES, table


def _max_deviation_tan(geo: dict, n_max: float) -> float:
    """Tan of the largest deviation from the vertical that a facet gives a vertical ray.

    A facet inclined by ``a`` refracts light leaving the glass (index ``n_max``, the
    highest on the wavelength grid) to ``asin(n sin a)``, a deviation of
    ``asin(n sin a) - a``; beyond the critical angle no light leaves it.

    Parameters
    ----------
    geo : dict
        :func:`prepare_geometry`'s arrays (segment edge vectors and kinds).
    n_max : float
    """
    sel = geo["seg_kind"] == SEG_FACET
    e = geo["seg4"][sel, 2:4]
    if e.shape[0] == 0:
        return 0.0
    s_a = np.abs(e[:, 1]) / np.hypot(e[:, 0], e[:, 1])  # sin a, a in [0, π/2]
    s = n_max * s_a
    ok = s < 1.0
    if not np.any(ok):
        return 0.0
    a = np.arcsin(s_a[ok])
    return float(max(0.0, np.max(np.tan(np.arcsin(s[ok]) - a))))


def prepare_geometry(geometry: LensGeometry, edge_radius: float = 0.0, *,
                     fill_weight: float = 1.0, sun_diameter: float = 0.0,
                     n_min: float = 1.0) -> dict:
    """Arrays of the kernels: segments, rows sorted by y, per-row x-grids, emission cells.

    Parameters
    ----------
    geometry : LensGeometry
    edge_radius : float
        Fillet radius of convex bottom corners, metres (sets the tangent lengths).
    fill_weight : float
        Importance of the emission over everything but the facets, relative to that over
        the facets (1: uniform emission; see :func:`emission_cells`).
    sun_diameter : float
        Angular diameter of the sun, radians: widens the facets' emission cells by the
        sideways drift of sunlight through the lens's thickness.
    n_min : float
        Lowest refractive index of the run: sunlight refracted at the flat top drifts
        at most ``tan(asin(sin(sun radius) / n_min))`` per unit depth (1: the drift in
        air, an upper bound).

    Returns
    -------
    dict
        The tables of :class:`anaglyph_caustics._kernels.photon.GeometryTables` and
        :class:`~anaglyph_caustics._kernels.photon.Source` (see :func:`_kernel_tables`) plus
        ``seg_row_image`` / ``seg_pixel`` (label of each segment), ``top_area``.
        A row with one flat-top segment is stored from that segment on (the same
        polygon). ``row_hf[r]`` marks a *height-field* row: a full-width top (its
        segment ``row_top_seg[r]``, the row's first) over a chain of segments
        ``row_top_seg[r] + 1 ... row_end[r] - 1`` that never go back in x, so the glass
        below the top is z_b(x) ≤ z ≤ z_top. ``hf_first`` gives, per x-bin, the first
        chain segment reaching the bin, and ``blk_z`` the z-range of each block of
        ``BLOCK`` consecutive segments; the kernel walks such rows along the chain.
        ``seg_tooth[s]`` is the other flank of the zigzag tooth whose flank is chain
        segment ``s`` (a V: down to the right, then up), or −1; the kernel traces the
        total reflections inside such a tooth without the walk.
    """
    if not isinstance(geometry, LensGeometry) or len(geometry.rows) == 0:
        raise InputError(
            "trace needs a LensGeometry with at least one row; build the geometry first"
        )
    rows = sorted(geometry.rows, key=lambda rp: rp.y_min)
    n_rows = len(rows)
    verts = []
    for rp in rows:
        v = np.asarray(rp.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise InputError(
                f"row {rp.row}: outline needs an (N, 2) array of (x, z) vertices, N ≥ 3"
            )
        if not rp.y_max > rp.y_min:
            raise InputError(f"row {rp.row}: y_max must exceed y_min")
        if not (len(rp.segment_kind) == len(rp.segment_pixel) == len(v)):
            raise InputError(
                f"row {rp.row}: {len(v)} vertices but {len(rp.segment_kind)} segment kinds "
                f"and {len(rp.segment_pixel)} segment pixels; give one of each per vertex"
            )
        verts.append(v)
    counts = np.array([len(v) for v in verts], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    m = int(starts[-1])
    seg4 = np.empty((m, 4))
    kind = np.empty(m, dtype=np.int8)
    pix = np.empty(m, dtype=np.int32)
    prev = np.empty(m, dtype=np.int64)
    nxt = np.empty(m, dtype=np.int64)
    seg_len = np.empty(m)
    nx = np.empty(m)
    nz = np.empty(m)
    ext = np.empty((n_rows, 4))
    row_area = np.empty(n_rows)
    n_top = np.empty(n_rows, dtype=np.int64)
    err = np.empty(n_rows, dtype=np.int64)
    # a row with one flat top is stored from it on: the rest of the outline is then one
    # chain of segments, from the top's left end round to its right end
    _ks.outline_segments(
        np.concatenate(verts),
        np.concatenate([np.asarray(rp.segment_kind, dtype=np.int8) for rp in rows]),
        np.concatenate([np.asarray(rp.segment_pixel, dtype=np.int32) for rp in rows]),
        starts, SEG_TOP, seg4, kind, pix, prev, nxt, seg_len, nx, nz, ext, row_area, n_top,
        err)
    for r in np.flatnonzero(err):
        rp = rows[r]
        if err[r] == _ks.OUTLINE_NOT_FINITE:
            raise InputError(
                f"row {rp.row}: outline has a vertex that is NaN or infinite; give finite "
                "(x, z) metres"
            )
        if err[r] == _ks.OUTLINE_NOT_CCW:
            raise InputError(
                f"row {rp.row}: outline is clockwise or degenerate (area {row_area[r]:g} m²); "
                "give its vertices counter-clockwise"
            )
        raise InputError(f"row {rp.row}: outline has repeated vertices; remove them")
    imrow = np.repeat(np.array([rp.row for rp in rows], dtype=np.int32), counts)
    ax, az, ex, ez = seg4.T
    y0 = np.array([rp.y_min for rp in rows], dtype=float)
    y1 = np.array([rp.y_max for rp in rows], dtype=float)
    xmin, xmax, zmin, zmax = (np.ascontiguousarray(ext[:, i]) for i in range(4))
    if np.any(y0[1:] < y1[:-1] - 1e-12):
        raise InputError("lens rows overlap in y; each row needs its own [y_min, y_max]")
    # turning angle at the start vertex of every segment (> 0: convex corner); the kernel
    # reads it (and the fillets' tangent lengths) only for rounded edges
    turn = np.zeros_like(seg_len)
    tlen = np.zeros_like(turn)
    if edge_radius > 0:
        epx, epz = ex[prev], ez[prev]
        turn = np.arctan2(epx * ez - epz * ex, epx * ex + epz * ez)
        ok = (turn > 0) & (kind != SEG_TOP) & (kind[prev] != SEG_TOP)
        tl = edge_radius * np.tan(0.5 * np.clip(turn, 0.0, np.pi * 0.999))
        tl = np.minimum(tl, 0.5 * np.minimum(seg_len, seg_len[prev]))
        tlen = np.where(ok, tl, 0.0)
    z_top = float(max(geometry.z_top, zmax.max()))
    # rows whose one flat top (now their first segment) spans their whole width at z_top:
    # the first hit is known, and the kernels intersect it in closed form
    s_top = starts[:-1]
    # (the top's end vertex is the next segment's start: ax + ex may differ from it in
    # the last bit, which made whole lenses miss the height-field path)
    full = ((n_top == 1) & (kind[s_top] == SEG_TOP) & (ez[s_top] == 0.0)
            & (az[s_top] == z_top) & (ax[s_top] == xmax) & (ax[nxt[s_top]] == xmin))
    row_top_seg = np.where(full, s_top, -1).astype(np.int64)
    # per-row uniform x-grids (one bin per segment), CSR lists of overlapping segments;
    # height-field rows (a full-width top over a chain going left to right, every
    # e_x >= 0, so the outline below the top is z_b(x)): the kernels walk that chain
    row_nb = np.maximum(1, counts).astype(np.int64)
    row_x0 = xmin.copy()
    row_bw = (xmax - xmin) / row_nb
    if np.any(row_bw <= 0):
        raise InputError("a row outline has zero width in x; check the geometry")
    row_cell0 = np.concatenate([[0], np.cumsum(row_nb)[:-1]]).astype(np.int64)
    n_cells = int(row_nb.sum())
    cell_count = np.zeros(n_cells, dtype=np.int64)
    row_hf = np.empty(n_rows, dtype=np.bool_)
    _ks.count_bins(seg4, starts, row_top_seg, row_x0, row_bw, row_nb, row_cell0, cell_count,
                   row_hf)
    cell_ptr = np.concatenate([[0], np.cumsum(cell_count)]).astype(np.int64)
    # int32: half the memory traffic; grouped by bin in segment order
    cell_seg = np.empty(int(cell_ptr[-1]), dtype=np.int32)
    hf_first = np.zeros(n_cells, dtype=np.int64)
    # z-range of every block of _kh.BLOCK consecutive segments (the chain walk skips a block
    # that a ray passes wholly above or below)
    blk_z = np.empty((-(-m // _kh.BLOCK), 2))
    # zigzag teeth of height-field rows: a descending flank followed by an ascending one
    # (a V, glass above) are each other's partner (the kernel's two-reflection shortcut)
    seg_tooth = np.empty(m, dtype=np.int32)  # int32: less memory traffic, as cell_seg
    _ks.row_tables(seg4, kind, starts, row_top_seg, row_hf, row_x0, row_bw, row_nb, row_cell0,
                   cell_ptr, _kh.BLOCK, SEG_ZIGZAG, cell_seg, hf_first, blk_z, seg_tooth)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(np.concatenate([y0, y1])))))
    row_up = np.full(n_rows, -1, dtype=np.int64)
    row_down = np.full(n_rows, -1, dtype=np.int64)
    touch = np.abs(y0[1:] - y1[:-1]) <= tol
    row_up[:-1][touch] = np.arange(1, n_rows)[touch]
    row_down[1:][touch] = np.arange(n_rows - 1)[touch]
    area = (xmax - xmin) * (y1 - y0)
    row_cdf = np.cumsum(area)
    # the farthest a sun ray drifts sideways in the glass (Snell at the flat top)
    margin = (z_top - float(zmin.min())) * math.tan(
        math.asin(math.sin(0.5 * sun_diameter) / max(1.0, n_min))) + 1e-9
    em = emission_cells(seg4, kind, starts, xmin, xmax, y0, y1, fill_weight, margin,
                        seg_pixel=pix)
    return {
        **em,
        "seg4": seg4,
        "nx": nx, "nz": nz, "seg_len": seg_len,
        "seg_kind": kind, "seg_prev": prev, "seg_next": nxt, "vtx_turn": turn,
        "vtx_tlen": tlen,
        "row_y0": y0, "row_y1": y1, "row_xmin": xmin, "row_xmax": xmax, "row_zmin": zmin,
        "row_zmax": zmax, "row_up": row_up, "row_down": row_down, "row_nb": row_nb,
        "row_x0": row_x0, "row_bw": row_bw, "row_inv_bw": 1.0 / row_bw,
        "row_cell0": row_cell0,
        "cell_ptr": cell_ptr, "cell_seg": cell_seg,
        "row_cdf": row_cdf,
        "row_top_seg": row_top_seg, "row_hf": row_hf, "row_end": starts[1:].astype(np.int64),
        "hf_first": hf_first, "blk_z": blk_z, "seg_tooth": seg_tooth, "z_top": z_top,
        "z_low": float(zmin.min()),
        "seg_row_image": imrow, "seg_pixel": pix, "top_area": float(area.sum()),
    }


def emission_cells(seg4, kind, starts, xmin, xmax, y0, y1, fill_weight, margin,
                   seg_pixel=None) -> dict:
    """Emission cells of the tracer: where photons start, and the weight they carry.

    Importance sampling of the sunlit top (an unbiased estimator with fewer photons
    wasted): every row's x-range is cut into cells, those over its facets (each facet's
    x-interval widened by ``margin``, overlapping ones merged into one run) and the rest
    (the zigzag fill, steps, the ends) of importance ``fill_weight``. The facets are
    weighted so that every pixel gets the same expected number of photons: pixel p,
    whose facets cover the area a_p (margins included), has the importance ``ā / a_p``
    (ā the mean of a_p over the lens's pixels; unlabelled facets count as pixels of
    their own), at least ``fill_weight``; a run holding facets of several pixels has
    their area-weighted mean. The per-pixel relative noise of the direct light is then
    the same everywhere instead of ∝ 1/√a_p (a small facet, a dim pixel, got few
    photons). Photons are emitted with a density ∝ importance, stratified over the
    cells' sampled areas (area × importance) laid end to end, and a photon from cell c
    carries the weight ``W / (A · imp_c)`` (W the summed sampled area, A the top area):
    the expected weight per unit area is 1 everywhere, so every image and moment keeps
    its expectation, ghosts included; only the noise moves, from the fill, whose light
    mostly goes back up, to the facets, and between pixels. With ``fill_weight = 1``
    the cells are the rows and every weight is 1, the uniform emission.

    Parameters
    ----------
    seg4, kind, starts : ndarray
        Segments ``(ax, az, ex, ez)``, their kinds and the rows' first segments (as in
        :func:`prepare_geometry`).
    xmin, xmax, y0, y1 : ndarray of shape (R,)
        Rows' x- and y-ranges, metres.
    fill_weight : float
        Importance outside the facets, in (0, 1].
    margin : float
        Widening of each facet's cell on both sides, metres.
    seg_pixel : ndarray of shape (M,), optional
        Pixel column of each segment within its row (-1: none); facets of one row with
        the same column belong to one pixel. Without it every facet is its own pixel.

    Returns
    -------
    dict
        ``em_cdf`` (cumulative sampled area, m²), ``em_guide``, ``em_row``, ``em_x0`` (m),
        ``em_inv_h`` (1 / (importance · row height), 1/m) and ``em_weight`` (photon
        weight) per cell; ``em_seg_weight`` (M,): the weight of the photons emitted over
        each facet segment (its run's; 0 for other segments).
    """
    h = y1 - y0
    n_rows = xmin.size
    m = seg4.shape[0]
    if fill_weight == 1.0:
        cdf = np.cumsum((xmax - xmin) * h)
        return {"em_cdf": cdf, "em_guide": _kr.make_guide(cdf),
                "em_row": np.arange(n_rows, dtype=np.int64), "em_x0": xmin.copy(),
                "em_inv_h": 1.0 / h, "em_weight": np.ones(n_rows),
                "em_seg_weight": np.where(kind == SEG_FACET, 1.0, 0.0)}
    pix_all = np.full(m, -1, dtype=np.int64) if seg_pixel is None else np.asarray(
        seg_pixel, dtype=np.int64)
    # pass 1: every row's facet intervals and the area of each pixel's facets
    per_row = []
    pix_area = []  # one entry per pixel of the lens (a row's column, or a bare facet)
    for r in range(n_rows):
        sl = slice(int(starts[r]), int(starts[r + 1]))
        fac = np.flatnonzero(kind[sl] == SEG_FACET)
        ax = seg4[sl, 0][fac]
        bx = ax + seg4[sl, 2][fac]
        lo = np.clip(np.minimum(ax, bx) - margin, xmin[r], xmax[r])
        hi = np.clip(np.maximum(ax, bx) + margin, xmin[r], xmax[r])
        col = pix_all[sl][fac]
        # a pixel index per facet: its column's within the row, or its own if unlabelled
        key = np.where(col >= 0, col, -1 - np.arange(fac.size))
        uniq, inv = np.unique(key, return_inverse=True)
        area = np.bincount(inv, weights=(hi - lo) * h[r], minlength=uniq.size)
        per_row.append((fac + int(starts[r]), lo, hi, inv.ravel(), len(pix_area)))
        pix_area.extend(area.tolist())
    pix_area = np.asarray(pix_area, dtype=float)
    pos = pix_area > 0
    mean_area = float(pix_area[pos].mean()) if pos.any() else 1.0
    pix_imp = np.where(pos, mean_area / np.where(pos, pix_area, 1.0), 1.0)
    pix_imp = np.maximum(pix_imp, fill_weight)
    # pass 2: the cells of each row, fill and facet runs, and each facet's run
    rows, x0s, x1s, imps, seg_cell = [], [], [], [], np.full(m, -1, dtype=np.int64)
    n_cells = 0
    for r, (segs, lo, hi, inv, p0) in enumerate(per_row):
        f_imp = pix_imp[p0 + inv] if segs.size else np.zeros(0)
        order = np.argsort(lo, kind="stable")
        lo, hi, segs, f_imp = lo[order], hi[order], segs[order], f_imp[order]
        hi_run = np.maximum.accumulate(hi) if hi.size else hi
        # merge overlapping facet intervals: a new run starts where lo passes the
        # furthest end so far
        new = np.ones(lo.size, dtype=bool)
        new[1:] = lo[1:] > hi_run[:-1]
        run_of = np.cumsum(new) - 1
        run_lo = lo[new]
        run_hi = np.append(hi_run[np.flatnonzero(new)[1:] - 1], hi_run[-1:]) if lo.size else hi
        # a run's importance: its facets' area-weighted mean (a facet of zero width counts)
        fa = hi - lo + 1e-300
        run_imp = (np.bincount(run_of, weights=fa * f_imp, minlength=run_lo.size)
                   / np.bincount(run_of, weights=fa, minlength=run_lo.size))
        # cells between consecutive edges: fill, facet run, fill, ..., fill; empty ones go
        e = np.concatenate([[xmin[r]], np.column_stack([run_lo, run_hi]).ravel(), [xmax[r]]])
        imp = np.full(e.size - 1, fill_weight)
        imp[1::2] = run_imp
        keep = e[1:] > e[:-1]
        # the cell index of each kept cell, in the concatenation below
        new_idx = np.cumsum(keep) - 1 + n_cells
        run_cell = np.where(keep[1::2], new_idx[1::2], -1)  # -1: a run of zero width
        seg_cell[segs] = run_cell[run_of]
        imp = imp[keep]
        e = np.concatenate([e[:1], e[1:][keep]])
        n_cells += imp.size
        rows.append(np.full(len(imp), r, dtype=np.int64))
        x0s.append(e[:-1])
        x1s.append(e[1:])
        imps.append(np.asarray(imp))
    row = np.concatenate(rows)
    x0 = np.concatenate(x0s)
    imp = np.concatenate(imps)
    hr = h[row]
    cdf = np.cumsum((np.concatenate(x1s) - x0) * hr * imp)
    top_area = float(np.sum((xmax - xmin) * h))
    weight = (float(cdf[-1]) / top_area) / imp
    seg_weight = np.where(seg_cell >= 0, weight[np.maximum(seg_cell, 0)], 0.0)
    return {"em_cdf": cdf, "em_guide": _kr.make_guide(cdf), "em_row": row, "em_x0": x0,
            "em_inv_h": 1.0 / (imp * hr), "em_weight": weight, "em_seg_weight": seg_weight}


def _qmc_shift(params: SimulationParameters) -> np.ndarray:
    """Random shifts of the sun-direction and wavelength sequence, or none.

    Importance-sampled emission (``fill_weight < 1``) takes each photon's sun direction,
    wavelength and first two Fresnel decisions from a Kronecker sequence over the photon
    index (:data:`~anaglyph_caustics._kernels.photon.QMC_STEP`) shifted by five random
    words drawn from the run's seed (Cranley-Patterson rotation: each photon's five
    numbers are jointly uniform, so the estimate stays unbiased); uniform emission
    draws them from the photon's stream (an empty array).
    """
    if params.fill_weight == 1.0:
        return np.zeros(0, dtype=np.uint64)
    rng = np.random.default_rng([int(params.seed), 0x51A7])
    return rng.integers(0, 2**64, size=5, dtype=np.uint64)


def _pixel_weight(geo: dict, h_img: int, w_img: int) -> np.ndarray:
    """Weight of the photons emitted over each pixel's facets, shape (H, W).

    The facets' run weights (``em_seg_weight``) averaged over each pixel's facets by
    their widths (the same weight wherever a pixel's facets share its importance); the
    largest weight (the fill's, whence any direct light of such a pixel comes) where a
    pixel has no facet with photons emitted over it.
    """
    w_fill = float(np.max(geo["em_weight"]))
    lab = (geo["seg_kind"] == SEG_FACET) & (geo["seg_pixel"] >= 0) & (geo["em_seg_weight"] > 0)
    w = geo["em_seg_weight"][lab]
    if np.all(w == 1.0) and w_fill == 1.0:
        return np.ones((h_img, w_img))
    flat = geo["seg_row_image"][lab].astype(np.int64) * w_img + geo["seg_pixel"][lab]
    width = np.abs(geo["seg4"][lab, 2]) + 1e-300
    num = np.bincount(flat, weights=width * w, minlength=h_img * w_img)
    den = np.bincount(flat, weights=width, minlength=h_img * w_img)
    out = np.where(den > 0, num / np.where(den > 0, den, 1.0), w_fill)
    return out.reshape(h_img, w_img)


#: Fates of TraceResult's counts and their kernel codes.
_FATES = (
    ("to_screen_direct", _k.STATUS_DIRECT),
    ("to_screen_ghost", _k.STATUS_GHOST),
    ("returned_up", _k.STATUS_RETURNED),
    ("lost_side", _k.STATUS_SIDE),
    ("stray_max_bounces", _k.STATUS_STRAY),
)

def _kernel_tables(geo: dict) -> _k.GeometryTables:
    """Return the geometry tables of :func:`~anaglyph_caustics._kernels.photon.trace_batch`.

    Parameters
    ----------
    geo : dict
        :func:`prepare_geometry`'s arrays.

    Returns
    -------
    GeometryTables
        The named tuple of the kernel's geometry inputs, taken from ``geo`` by name.
    """
    return _k.GeometryTables(**{name: geo[name] for name in _k.GeometryTables._fields})


try:
    from numpy._core import multiarray as _np_multiarray
except ImportError:  # numpy < 2
    from numpy.core import multiarray as _np_multiarray
#: numpy's private switch of its huge-page advice for large arrays (None if absent).
_SET_MADVISE_HUGEPAGE = getattr(_np_multiarray, "_set_madvise_hugepage", None)
#: Float arrays of at least this size are zeroed by :func:`_kernels.trace_setup.zero_fill`.
_PARALLEL_ZERO_BYTES = 32 << 20


def _zeroed(shape, dtype=np.float64) -> np.ndarray:
    """Return zeros whose memory is already touched, in small pages, by this thread.

    The tracer's screen arrays and batch buffers are hundreds of MiB that the parallel
    kernels then touch in scattered order. Measured on the 2-core VM of
    ``docs/benchmarks.md``: first-touching 256 MiB of fresh memory costs 0.8 s in numpy's
    default transparent huge pages (it advises them for large arrays), 0.09 s in 4-KiB
    pages, and several times more when two threads fault at once in scattered order. So
    the memory is allocated with numpy's huge-page advice off (restored at once) and
    zeroed here, front to back: by the threads in consecutive parts for large float
    arrays (the screens, ≈ 240 MiB for 9 of them), by this thread otherwise.
    """
    setter = _SET_MADVISE_HUGEPAGE
    if setter is None:
        a = np.empty(shape, dtype=dtype)
    else:
        previous = setter(False)
        try:
            a = np.empty(shape, dtype=dtype)
        finally:
            setter(previous)
    if a.dtype == np.float64 and a.nbytes >= _PARALLEL_ZERO_BYTES:
        _ks.zero_fill(a.reshape(-1))
    else:
        a.fill(0)
    return a


def _channel_table(channels, params, grid):
    if channels is None:
        return default_channels(params, grid)
    if isinstance(channels, dict):
        names = tuple(str(k) for k in channels)
        table = None
        if channels:
            table = np.stack([np.asarray(v, dtype=float) for v in channels.values()])
    else:
        table = np.asarray(channels, dtype=float)
        names = tuple(f"c{i}" for i in range(table.shape[0])) if table.ndim == 2 else ()
    if table is None or table.ndim != 2 or table.shape[1] != grid.size or table.shape[0] < 1:
        raise InputError(
            f"channels must be a (C, {grid.size}) weight table over the wavelength grid "
            "(see tracer.wavelength_grid) or a dict of such rows"
        )
    if not np.all(np.isfinite(table)):
        raise InputError("channel weights must be finite numbers")
    return names, np.ascontiguousarray(table)


class TraceLens(NamedTuple):
    """A lens as the tracer sees it: the row outlines and the design screen's pixel grid.

    :func:`trace` takes one of these, or a :class:`anaglyph_caustics.Lens` (anything with
    ``design`` and ``geometry``), from which :meth:`from_design` builds it. Tests and
    benchmarks that trace a bare geometry without a design give the fields directly.

    Attributes
    ----------
    geometry : LensGeometry
        Row outlines (metres, screen plane z = 0).
    material : Material
        Lens material, for n(λ).
    pixel_x : ndarray of shape (W,)
        x of the image's pixel columns on the design screen, metres.
    pixel_y : ndarray of shape (H,)
        y of the image's pixel rows, metres (row 0 at the top).
    pixel_size, pixel_height : float
        Pixel pitch along x and y, metres.
    screen_distance : float
        z_h, the lens's reference height above the design screen (z = 0), metres.

    Examples
    --------
    >>> import numpy as np
    >>> from anaglyph_caustics.materials import get_material
    >>> from anaglyph_caustics.geometry_types import LensGeometry
    >>> lens = TraceLens(LensGeometry((), 0.21), get_material("pmma"), np.zeros(1),
    ...                  np.zeros(1), 1e-3, 1e-3, 0.2)
    >>> lens.screen_distance
    0.2
    """

    geometry: LensGeometry
    material: object
    pixel_x: np.ndarray
    pixel_y: np.ndarray
    pixel_size: float
    pixel_height: float
    screen_distance: float

    @classmethod
    def from_design(cls, design, geometry: LensGeometry) -> TraceLens:
        """Take the material and the pixel grid from a ``LensDesign``.

        Parameters
        ----------
        design : LensDesign
            The design the outlines were built from.
        geometry : LensGeometry
            The outlines to trace (as designed or as fabricated).

        Returns
        -------
        TraceLens
        """
        sp = design.params.setup
        return cls(geometry, design.params.material, np.asarray(design.pixel_x, float),
                   np.asarray(design.pixel_y, float), float(sp.pixel_size),
                   float(sp.pixel_height), float(design.screen_distance))


def as_trace_lens(lens, params: SimulationParameters | None = None) -> TraceLens:
    """Return what :func:`trace` traces: ``lens`` itself, or built from a design.

    Parameters
    ----------
    lens : TraceLens, Lens or LensFolder
        A :class:`TraceLens`, or an object with ``design`` and ``geometry`` (and
        optionally ``as_fabricated``): its outline is picked by ``params.outline``
        (:func:`select_outline`).
    params : SimulationParameters, optional
        For the outline.

    Raises
    ------
    InputError
        Anything else.
    """
    if isinstance(lens, TraceLens):
        return lens
    if hasattr(lens, "design") and hasattr(lens, "geometry"):
        outline = None if params is None else params.outline
        _, geo = select_outline(outline, lens.geometry, getattr(lens, "as_fabricated", None))
        return TraceLens.from_design(lens.design, geo)
    raise InputError(f"trace takes a Lens or a tracer.TraceLens, not a {type(lens).__name__}")


def trace(
    lens,
    params: SimulationParameters | None = None,
    *,
    channels=None,
    progress: bool = False,
    photon_range: tuple | None = None,
    eta=None,
) -> TraceResult:
    """Trace sunlight through a lens and bin it on one or more screens.

    Parameters
    ----------
    lens : Lens or TraceLens
        The lens: a :class:`anaglyph_caustics.Lens` (or anything with ``design`` and
        ``geometry``; the outline traced is the one ``params.outline`` picks,
        :func:`select_outline`), or a :class:`TraceLens` (row outlines and the design
        screen's pixel grid, metres).
    params : SimulationParameters, optional
        Run settings (default: ``SimulationParameters()``).
    channels : ndarray of shape (C, L) or dict of str to (L,), optional
        Weight table over :func:`wavelength_grid`; default :func:`default_channels`.
    progress : bool
        Show a progress bar (tqdm) over the batches.
    photon_range : tuple of int, optional
        ``(start, stop)``: trace only the photons with these global indices of the
        ``params.photons`` of the run (a unit of work of a distributed run,
        :mod:`.cluster`); the result holds their part of every sum and count, and
        ``emitted = stop - start``. Each photon's random stream and emission strip depend
        on its index alone, so the parts of a run add up to the whole run.
    eta : callable, optional
        Called once, after the first of several batches, with the estimated seconds the
        remaining batches take (at the first batch's rate, compilation included).

    Returns
    -------
    TraceResult

    Raises
    ------
    InputError
        Bad arguments, or screens whose arrays would not fit in memory
        (:func:`anaglyph_caustics.limits.check_memory`, checked before any allocation).

    Examples
    --------
    >>> from anaglyph_caustics import Lens
    >>> from anaglyph_caustics.simulation import SimulationParameters
    >>> lens = Lens.load("anaglyph-demo")                                  # doctest: +SKIP
    >>> trace(lens, SimulationParameters(photons=10**6, seed=1)).emitted   # doctest: +SKIP
    1000000
    """
    t = as_trace_lens(lens, params)
    return _trace_pixels(t.geometry, params, material=t.material, pixel_x=t.pixel_x,
                         pixel_y=t.pixel_y, pixel_size=t.pixel_size,
                         pixel_height=t.pixel_height, screen_distance=t.screen_distance,
                         channels=channels, progress=progress, photon_range=photon_range,
                         eta=eta)


def _trace_pixels(
    geometry: LensGeometry,
    params: SimulationParameters | None = None,
    *,
    material,
    pixel_x,
    pixel_y,
    pixel_size: float,
    pixel_height: float,
    screen_distance: float,
    channels=None,
    progress: bool = False,
    photon_range: tuple | None = None,
    eta=None,
) -> TraceResult:
    """Trace the outlines ``geometry`` over the given pixel grid (:func:`trace`'s body).

    ``material``, ``pixel_x`` (W,), ``pixel_y`` (H,), ``pixel_size``, ``pixel_height`` and
    ``screen_distance`` (metres) are the fields of a :class:`TraceLens`; the other
    arguments, the result and the errors are :func:`trace`'s.
    """
    from ..materials import Material

    params = SimulationParameters() if params is None else params
    if not isinstance(params, SimulationParameters):
        raise InputError("params must be a SimulationParameters")
    start, stop = (0, params.photons) if photon_range is None else (int(v) for v in photon_range)
    if not 0 <= start < stop <= params.photons:
        raise InputError(
            f"photon range {photon_range} must satisfy 0 <= start < stop <= {params.photons}"
        )
    if not isinstance(material, Material):
        raise InputError("material must be a materials.Material (see materials.get_material)")
    px = np.asarray(pixel_x, dtype=float).ravel()
    py = np.asarray(pixel_y, dtype=float).ravel()
    if px.size < 1 or py.size < 1 or not (np.all(np.isfinite(px)) and np.all(np.isfinite(py))):
        raise InputError("pixel_x and pixel_y must be non-empty arrays of finite metres")
    for name, v in (("pixel size", pixel_size), ("pixel height", pixel_height),
                    ("screen distance", screen_distance)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{name} must be a positive number of metres, got {v!r}")
    grid = wavelength_grid(params)
    n_of_k = np.asarray(material.refractive_index(grid, check=False), dtype=float).ravel()
    if not np.all(n_of_k > 1.0):
        raise InputError(f"material {material.name} has n ≤ 1 on the wavelength grid")
    geo = prepare_geometry(geometry, params.edge_radius, fill_weight=params.fill_weight,
                           sun_diameter=params.sun_diameter, n_min=float(np.min(n_of_k)))
    h_img, w_img = py.size, px.size
    bad = (geo["seg_pixel"] >= w_img) | ((geo["seg_pixel"] >= 0) & (
        (geo["seg_row_image"] < 0) | (geo["seg_row_image"] >= h_img)))
    if np.any(bad):
        raise InputError(
            f"the geometry labels facets outside the {h_img}×{w_img} image; pass the "
            "design's pixel_x and pixel_y"
        )
    names, table = _channel_table(channels, params, grid)
    red = params.filter_red or DEFAULT_FILTER_RED
    cyan = params.filter_cyan or DEFAULT_FILTER_CYAN
    label_w = np.ascontiguousarray(np.stack([np.ones_like(grid), red(grid), cyan(grid)]))
    mono = params.wavelengths is not None
    if mono:
        wl_cdf = np.ones(grid.size)
    else:
        spec = solar_spectrum(params.spectrum, grid)
        if not np.sum(spec) > 0:
            raise InputError(f"spectrum {params.spectrum} is zero over the wavelength range")
        wl_cdf = np.cumsum(spec)
    wl_guide = _kr.make_guide(wl_cdf)
    irradiance = solar_irradiance(params.wavelength_range)
    # a sun off the normal lights the top with cos(tilt) of the normal irradiance
    energy = irradiance * geo["top_area"] * math.cos(params.sun_tilt) / params.photons

    # screens and their grid
    z_h = float(screen_distance)
    sd = np.asarray(params.screen_distances if params.screen_distances is not None else (z_h,))
    screen_z = z_h - sd
    ss = params.supersample
    mg = MARGIN_PIXELS
    # on a screen at distance s the image spreads sideways by up to |s - z_h| tan(δ_max),
    # δ_max the largest deviation any facet gives: widen the grid in x to keep it whole
    mgx = mg + int(math.ceil(float(np.max(np.abs(sd - z_h))) * _max_deviation_tan(
        geo, float(np.max(n_of_k))) / pixel_size))
    # a tilted sun moves the whole image sideways, by more than tan(tilt) per unit height
    mgx += int(math.ceil(2.0 * float(np.max(sd)) * abs(math.tan(params.sun_tilt)) / pixel_size))
    x0 = float(px.min() - 0.5 * pixel_size - mgx * pixel_size)
    y1 = float(py.max() + 0.5 * pixel_height + mg * pixel_height)
    ws = (w_img + 2 * mgx) * ss
    hs = (h_img + 2 * mg) * ss
    bx = pixel_size / ss
    by = pixel_height / ss
    extent = (x0, x0 + ws * bx, y1 - hs * by, y1)
    # zeroed here, front to back, before the kernels touch them in scattered order (see
    # _zeroed): the first touch of fresh pages in scattered order from several threads
    # at once is many times slower, and these arrays are large
    from ..limits import check_memory

    nb = min(params.batch_size, stop - start)
    check_memory(
        f"the tracer's {sd.size} screen(s) of {hs}×{ws} bins",
        8.0 * (sd.size * hs * ws * table.shape[0] + sd.size * h_img * w_img * 12
               + h_img * w_img * 24) + 105.0 * nb,
        "give fewer or nearer --screens, a larger pixel size, or a smaller batch",
    )
    images = _zeroed((sd.size, hs, ws, table.shape[0]))
    line_moments = _zeroed((h_img, w_img, 3, 8))

    import numba

    nthreads = numba.get_num_threads()
    groups = min(sd.size, 2 * nthreads)  # about 2 tasks per thread for the binning
    stripes = max(1, -(-2 * nthreads // groups))
    out_pos = _zeroed((nb, 3))
    out_dir = _zeroed((nb, 3))
    out_k = _zeroed(nb, dtype=np.int32)
    out_status = _zeroed(nb, dtype=np.int8)
    out_lab_row = _zeroed(nb, dtype=np.int32)
    out_lab_col = _zeroed(nb, dtype=np.int32)
    out_w = _zeroed(nb)
    line = _zeroed((nb, 4))
    line_w = _zeroed(nb)
    line_k = _zeroed(nb, dtype=np.int32)
    line_row = _zeroed(nb, dtype=np.int32)
    line_col = _zeroed(nb, dtype=np.int32)
    tally = np.zeros(5, dtype=np.int64)
    tally_w = np.zeros(5)
    tables = _kernel_tables(geo)
    source = _k.Source(geo["em_cdf"], geo["em_guide"], geo["em_row"], geo["em_x0"],
                       geo["em_inv_h"], geo["em_weight"],
                       cos_sun=math.cos(0.5 * params.sun_diameter),
                       sun_tilt=float(params.sun_tilt), wl_cdf=wl_cdf, wl_guide=wl_guide,
                       mono=mono, qmc_shift=_qmc_shift(params))
    model = _k.Model(n_of_k, max_bounces=params.max_bounces,
                     glued=params.side_faces == "glued",
                     edge_radius=float(params.edge_radius),
                     ripple_slope=params.ripple_amplitude * 2 * math.pi / params.ripple_period,
                     ripple_k=2 * math.pi / params.ripple_period)
    outs = (out_pos, out_dir, out_k, out_status, out_lab_row, out_lab_col, out_w)
    chan_e = np.ascontiguousarray(energy * table.T)  # (L, C): W per photon and channel
    label_e = np.ascontiguousarray(energy * label_w.T)

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=stop - start, unit="photon", unit_scale=True, desc="tracing")
    t0 = time.perf_counter()
    done = start
    ghost_w = 0.0
    while done < stop:
        cnt = min(nb, stop - done)
        pos, dirn, kk, stt, lab_row, lab_col, wgt = (a[:cnt] for a in outs)
        _k.trace_batch(done, cnt, params.photons, params.seed, tables, source, model,
                       _k.Outputs(pos, dirn, kk, stt, lab_row, lab_col, wgt))
        if not params.ghost_light:  # the direct light alone: ghosts weigh nothing in the
            ghost = stt == _k.STATUS_GHOST  # images, their weight is kept for the fates
            ghost_w += float(wgt[ghost].sum())
            wgt[ghost] = 0.0
        m = _kb.landing_lines(pos, dirn, kk, stt, lab_row, lab_col, wgt, 2 * nthreads, line,
                              line_k, line_row, line_col, line_w, tally, tally_w)
        _kb.deposit(line, line_k, line_row, line_col, line_w, m, screen_z, x0, y1, 1.0 / bx,
                    1.0 / by, chan_e, label_e, groups, stripes, images, line_moments)
        if done == start and eta is not None and cnt < stop - start:
            rate = cnt / max(time.perf_counter() - t0, 1e-9)
            eta((stop - done - cnt) / rate)
        done += cnt
        if bar is not None:
            bar.update(cnt)
    tally_w[_k.STATUS_GHOST] += ghost_w
    moments = _zeroed((sd.size, h_img, w_img, 3, 4))
    _kb.screen_moments(line_moments, screen_z, moments)
    elapsed = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    return TraceResult(
        screen_distances=sd.astype(float),
        screen_z=screen_z.astype(float),
        extent=extent,
        grid_shape=(hs, ws),
        bin_size=(bx, by),
        images=images,
        channel_names=tuple(names),
        channels=table,
        wavelength_grid=grid,
        refractive_index=n_of_k,
        label_moments=moments,
        emitted=int(stop - start),
        to_screen_direct=int(tally[_k.STATUS_DIRECT]),
        to_screen_ghost=int(tally[_k.STATUS_GHOST]),
        returned_up=int(tally[_k.STATUS_RETURNED]),
        lost_side=int(tally[_k.STATUS_SIDE]),
        stray_max_bounces=int(tally[_k.STATUS_STRAY]),
        weighted_fates={name: float(tally_w[code]) for name, code in _FATES},
        facet_weight=float(geo["em_weight"][np.argmin(geo["em_weight"])]),
        pixel_weight=_pixel_weight(geo, h_img, w_img),
        energy_per_photon=float(energy),
        irradiance=float(irradiance),
        top_area=float(geo["top_area"]),
        params=params,
        elapsed_s=float(elapsed),
        photons_per_second=float((stop - start) / elapsed) if elapsed > 0 else math.inf,
    )
