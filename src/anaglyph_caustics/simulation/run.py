"""Simulate a lens folder: trace it, measure it, write ``simulation/``.

:func:`simulate` reads ``lens.json`` of a folder written by the design stage, traces the
lens with :func:`anaglyph_caustics.simulation.tracer.trace` and writes, atomically (into a
temporary sibling inside the lens folder, renamed at the end; an old ``simulation/`` is
replaced only once the new one is complete):

``caustic.png``
    The caustic on the design screen in sRGB (:mod:`.colour`: CIE 1931 2°, exposure such
    that the screen lit by the direct sun has Y = 1, the sun adapted to white).
``view_red.png``, ``view_cyan.png``
    Grey views through the red and the cyan filter (1 = the direct sun through the same
    filter).
``anaglyph.png``
    R = red view, G = B = cyan view.
``parallax.gif``
    The caustic (sRGB, same exposure) on every screen, nearest to farthest and back,
    0.15 s a frame, looping: the parallax seen without glasses when the lens moves.
``error_maps.png``
    Measured intensity and disparity errors against the target and the design, with
    colour bars.
``measured_intensity.npy``, ``measured_disparity.npy``, ``measured_parallax.npy``
    (H, W) float64: :class:`.measure.Measurement` ``intensity`` (comparable with I),
    ``disparity`` (metres, NaN where invalid), ``parallax`` (dx/dz); and the four error
    maps as ``intensity_error_target.npy`` etc.
``screen_depth.png``, ``screen_*.npy``
    What a viewer sees (:mod:`.screen`): the ideal views of the target, the target's
    disparity in the red view, and the disparity a stereo matcher recovers from the
    ideal and from the traced views ("perceived depth"), (Hs, Ws), fractions of the
    range; their statistics are ``metrics.json``'s ``screen`` section.
``screen_image.npy``
    (Hs, Ws, C) float32: the tracer's binned energies per channel on the design screen
    (``channel_names`` in ``metrics.json``), joules per bin.
``metrics.json``
    Photon counts, throughput, stray light, errors, correlation, parallax, the screens,
    the tracer's speed and every simulation parameter.

Default screens: 9 lens-to-screen distances from 0.8 z_h to 1.2 z_h in equal steps (the
fifth is the design distance z_h); user-given screens always get z_h added if missing.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .._atomic import PACKAGE_NAME
from .._jsonutil import jsonable
from .._version import __version__
from ..errors import InputError
from . import colour as col
from . import measure as meas
from .parameters import select_outline

__all__ = [
    "DEFAULT_SCREEN_COUNT",
    "DEFAULT_SCREEN_SPAN",
    "GIF_FRAME_S",
    "default_screen_distances",
    "with_design_screen",
    "sun_reference",
    "filter_spectra",
    "analyse",
    "write_outputs",
    "write_simulation_folder",
    "simulate",
    "select_outline",
    "trace_lens",
    "compare_outlines",
    "COMPARISON_FOLDER",
]

#: Screens of the default parallax sequence and their span in units of z_h.
DEFAULT_SCREEN_COUNT = 9
DEFAULT_SCREEN_SPAN = (0.8, 1.2)
#: Display time of one frame of ``parallax.gif``, seconds.
GIF_FRAME_S = 0.15

#: Folder of the second simulation that ``simulate(..., compare=True)`` writes, by outline.
COMPARISON_FOLDER = {"as_designed": "simulation-as-designed",
                     "as_fabricated": "simulation-as-fabricated"}

#: Threads that encode the pictures of :func:`write_outputs` beside the arrays' writer.
_WRITERS = 2

#: The tracer's default channels (``tracer.DEFAULT_CHANNEL_NAMES``) that the pictures use.
_CHANNELS = ("energy", "X", "Y", "Z", "red", "cyan")


def default_screen_distances(
    z_h: float, count: int = DEFAULT_SCREEN_COUNT, span=DEFAULT_SCREEN_SPAN
):
    """``count`` lens-to-screen distances evenly from ``span[0] z_h`` to ``span[1] z_h`` (m)."""
    if not (math.isfinite(z_h) and z_h > 0):
        raise InputError(f"screen distance z_h must be positive metres, got {z_h!r}")
    return tuple(float(v) for v in np.linspace(span[0], span[1], int(count)) * z_h)


def with_design_screen(distances, z_h: float) -> tuple:
    """Sort the screens and add the design distance ``z_h`` if none is within 1 nm of it."""
    d = sorted(float(v) for v in distances)
    if not any(abs(v - z_h) < 1e-9 for v in d):
        d = sorted(d + [float(z_h)])
    return tuple(d)


def _emission_area(result, geometry) -> float:
    """Area over which the tracer emitted photons, m² (each row's x-extent × its height)."""
    a = getattr(result, "top_area", None)
    if a is not None:
        return float(a)
    area = 0.0
    for row in geometry.rows:
        x = np.asarray(row.vertices)[:, 0]
        area += (x.max() - x.min()) * (row.y_max - row.y_min)
    return float(area)


def _photon_spectrum(params, wavelength_grid=None):
    """Give the wavelengths the tracer's photons carry and their relative counts.

    Equal shares of the monochromatic passes (``params.wavelengths``), or the source
    spectrum on the tracer's grid (default: 1 nm over ``params.wavelength_range``).
    Returns ``(wl, p)``, arrays of shape (L,), metres and unnormalised weights.
    """
    from . import spectra

    if params.wavelengths is not None:
        wl = np.asarray(params.wavelengths, dtype=float)
        return wl, np.ones_like(wl)
    if wavelength_grid is None:
        lo, hi = params.wavelength_range
        wavelength_grid = np.arange(lo, hi + 0.5e-9, 1e-9)
    wl = np.asarray(wavelength_grid, dtype=float)
    return wl, spectra.solar_spectrum(params.spectrum, wl)


def sun_reference(params, *, wavelength_grid=None, channels=None, names=None) -> dict:
    """Mean per-photon channel weights of the tracer's source, for the exposure.

    A photon of energy ``e`` and wavelength λ adds ``e · f(λ)`` to channel ``f`` of
    ``[1, x̄, ȳ, z̄, T_red, T_cyan]``; averaged over the photons' wavelength distribution
    (the spectrum on the tracer's grid, photons per grid wavelength ∝ spectral power, or
    equal shares of the monochromatic passes).

    Parameters
    ----------
    params : SimulationParameters
    wavelength_grid : ndarray of shape (L,), optional
        The tracer's grid (default: 1 nm over ``params.wavelength_range``).
    channels : ndarray of shape (C, L), optional
        The tracer's channel table; with ``names``, its rows for the six channels are
        used instead of the default CMFs and filters.
    names : sequence of str, optional
        Names of the rows of ``channels``.

    Returns
    -------
    dict
        ``"mean_weight"``: ndarray of shape (6,), the channels' mean weight per unit energy;
        ``"filter_sample_fraction"``: ``(k_red, k_cyan)``, ``E[T]²/E[T²]`` of the two
        filters (see :func:`.measure.measure`).
    """
    from . import spectra

    wl, p = _photon_spectrum(params, wavelength_grid)
    p = p / p.sum()
    fr = params.filter_red or spectra.DEFAULT_FILTER_RED
    fc = params.filter_cyan or spectra.DEFAULT_FILTER_CYAN
    if channels is not None and names is not None:
        tab = np.asarray(channels, dtype=float)
        f = np.column_stack([tab[list(names).index(c)] for c in _CHANNELS])
    else:
        f = np.column_stack([np.ones_like(wl), spectra.cie_cmfs(wl), fr(wl), fc(wl)])
    mean = p @ f
    mean_sq = p @ (f * f)
    k = np.divide(mean**2, mean_sq, out=np.zeros_like(mean), where=mean_sq > 0)
    return {"mean_weight": mean, "filter_sample_fraction": (float(k[4]), float(k[5]))}


def _nanmean_abs(v):
    """Mean of ``|v|`` over its finite entries; None if there are none (one screen only)."""
    v = np.abs(np.asarray(v, dtype=float))
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


def _finite(x):
    """JSON-ready: NaN/inf → None, numpy scalars → Python, arrays → lists, recursively."""
    return jsonable(x)


def analyse(result, design, geometry) -> tuple[dict, dict, dict]:
    """Pictures, arrays and metrics of a traced lens (no files).

    Parameters
    ----------
    result : TraceResult
        From :func:`~anaglyph_caustics.simulation.tracer.trace` with the default channels.
    design : LensDesign
    geometry : LensGeometry

    Returns
    -------
    images : dict
        ``caustic``, ``view_red``, ``view_cyan``, ``anaglyph`` (arrays in [0, 1]) and
        ``parallax_frames`` (list of (Hs, Ws, 3)).
    arrays : dict of ndarray
        Measured maps and error maps, (H, W).
    metrics : dict
        JSON-ready (see the module notes).
    """
    params = result.params
    names = tuple(getattr(result, "channel_names", _CHANNELS))
    missing = [c for c in _CHANNELS if c not in names]
    if missing:
        raise InputError(f"trace result lacks channels {missing}; trace with the default channels")
    ch = {c: names.index(c) for c in _CHANNELS}
    z = np.asarray(result.screen_distances, dtype=float)
    z_h = float(design.screen_distance)
    s_design = int(np.argmin(np.abs(z - z_h)))
    x0, x1, y0, y1 = (float(v) for v in result.extent)
    hs, ws = result.grid_shape
    bin_area = (x1 - x0) / ws * (y1 - y0) / hs
    e_total = float(result.emitted) * float(result.energy_per_photon)
    e_per_area = e_total / _emission_area(result, geometry)
    ref_all = sun_reference(
        params,
        wavelength_grid=getattr(result, "wavelength_grid", None),
        channels=getattr(result, "channels", None),
        names=names,
    )
    ref = ref_all["mean_weight"]
    sun_bin = e_per_area * bin_area * ref  # what one bin gets from the direct sun, per channel
    img = np.asarray(result.images, dtype=float)

    def caustic(s):
        xyz = img[s][..., [ch["X"], ch["Y"], ch["Z"]]]
        if not sun_bin[2] > 0:  # e.g. a monochromatic run outside the visible: black
            return np.zeros(xyz.shape)
        return col.xyz_to_srgb(xyz, sun_bin[1:4])

    def view(name, k):
        v = img[s_design][..., ch[name]]
        if not sun_bin[k] > 0:  # the filter passes none of the source's light
            return np.zeros(v.shape)
        return v / sun_bin[k]

    view_red = view("red", 4)
    view_cyan = view("cyan", 5)
    from concurrent.futures import ThreadPoolExecutor

    from .screen import screen_ideal_views

    # the screen-space metrics' ideal views first, alone: their many small numpy steps,
    # each a round trip of the GIL, crawl beside a busy main thread. The rest of the
    # metrics (mostly OpenCV, SciPy and numba, which release the GIL) run in a thread
    # beside the pictures and the facet-labelled measurement; the same numbers
    ideal = screen_ideal_views(design, tuple(result.extent), view_red.shape,
                               sun_diameter=float(params.sun_diameter))
    pool = ThreadPoolExecutor(max_workers=1)
    screen_job = pool.submit(_screen_metrics, view_red, view_cyan, design, result, ideal)
    pool.shutdown(wait=False)  # the job runs on; its result (or error) is taken below
    frames = [caustic(s) for s in range(len(z))]
    images = {
        "caustic": frames[s_design],
        "view_red": col.grey_to_srgb(view_red),
        "view_cyan": col.grey_to_srgb(view_cyan),
        "anaglyph": col.anaglyph(view_red, view_cyan),
        "parallax_frames": frames + frames[-2:0:-1],
    }

    sp = design.params.setup
    m = meas.measure(
        result.label_moments,
        screen_distances=z,
        design_distance=z_h,
        patch_energy=e_per_area * sp.pixel_size * sp.pixel_height,
        energy_per_photon=meas.label_photon_energy(result),
        overall_intensity=float(design.params.overall_intensity),
        filter_sample_fraction=ref_all["filter_sample_fraction"],
    )
    maps, stats = meas.compare_with_design(m, design)
    arrays = {
        "measured_intensity": m.intensity,
        "measured_disparity": m.disparity,
        "measured_disparity_stderr": m.disparity_stderr,
        "measured_parallax": m.parallax,
        **maps,
    }
    emitted = int(result.emitted)
    counts = {
        k: int(getattr(result, k))
        for k in (
            "emitted",
            "to_screen_direct",
            "to_screen_ghost",
            "returned_up",
            "lost_side",
            "stray_max_bounces",
        )
    }
    # fractions of the light: the photons' summed weights (the counts for uniform emission)
    fate = dict(getattr(result, "weighted_fates", None) or counts)
    stray = fate["to_screen_ghost"] + fate["lost_side"] + fate["stray_max_bounces"]
    active = np.asarray(design.active, bool)
    metrics = {
        "photons": counts,
        "light_throughput": (fate["to_screen_direct"] + fate["to_screen_ghost"]) / emitted,
        "direct_fraction": fate["to_screen_direct"] / emitted,
        "stray_light_fraction": stray / emitted,
        "energy_on_design_screen_grid_fraction": float(img[s_design][..., ch["energy"]].sum())
        / e_total,
        "intensity_error_target": stats["intensity_error_target"],
        "intensity_error_design": stats["intensity_error_design"],
        "disparity_error_target_fraction_of_range": stats["disparity_error_target"],
        "disparity_error_design_fraction_of_range": stats["disparity_error_design"],
        "intensity_correlation": stats["intensity_correlation"],
        "intensity_correlation_target": stats["intensity_correlation_target"],
        "disparity_range_m": stats["disparity_range_m"],
        "disparity_error_mean_percent_of_range": stats["disparity_error_mean_percent_of_range"],
        "disparity_error_mean_percent_of_range_target": stats[
            "disparity_error_mean_percent_of_range_target"
        ],
        "disparity_valid_fraction": stats["valid_fraction"],
        "disparity_stderr_mean_percent_of_range": stats["disparity_stderr_mean_percent_of_range"],
        "disparity_measured_vs_designed_slope": stats["disparity_designed_vs_measured_slope"],
        "parallax": {
            "measured_mean_abs": _nanmean_abs(m.parallax[active]),
            "designed_mean_abs": float(np.nanmean(np.abs(design.designed_parallax[active])))
            if active.any()
            else None,
            "error_design": stats["parallax_error_design"],
            "measured_vs_designed_slope": stats["parallax_designed_vs_measured_slope"],
            "definition": "least-squares slope dx/dz of each pixel's light centroid "
            "over the screens",
        },
        "screens": {
            "distances_m": z.tolist(),
            "design_index": s_design,
            "design_distance_m": z_h,
            "grid_extent_m": [x0, x1, y0, y1],
            "grid_shape": [int(hs), int(ws)],
        },
        "exposure": {
            "caustic": "Y / Y(direct sun on the same area) = 1; sun chromaticity adapted "
            "to D65 (CAT02); sRGB",
            "views": "energy behind the filter / that of the direct sun behind it = 1; grey; "
            "sRGB transfer",
            "sun_bin_channels": dict(zip(_CHANNELS, sun_bin.tolist(), strict=True)),
        },
        "intensity_definition": "energy leaving through the pixel's facet / energy of a "
        "p_s x h_row patch of direct sun / S",
        "disparity_definition": "x-centroid behind the cyan filter - x-centroid behind the "
        "red filter, direct photons labelled by exit facet",
        "channel_names": list(names),
        "tracer": {
            "elapsed_s": float(result.elapsed_s),
            "photons_per_second": float(result.photons_per_second),
        },
        "parameters": params.to_dict(),
    }
    screen, screen_maps = screen_job.result()
    if params.material_floor:
        floor, floor_maps = _material_floor(screen, screen_maps, design, result, names)
        screen.update(floor)
        screen_maps.update(floor_maps)
    metrics["screen"] = screen
    arrays.update({f"screen_{k}": v for k, v in screen_maps.items()})
    return images, arrays, _finite(metrics)


def _screen_metrics(view_red, view_cyan, design, result, ideal=None):
    """:func:`.screen.screen_metrics` of the design screen's views (see that module)."""
    from .screen import screen_metrics

    return screen_metrics(view_red, view_cyan, design, tuple(result.extent),
                          sun_diameter=float(result.params.sun_diameter), ideal=ideal)


def filter_spectra(params, *, wavelength_grid=None, channels=None, names=None) -> dict:
    """Describe the light behind each filter as the tracer draws it: photons × T(λ).

    The same weights as :func:`sun_reference`'s ``T_red`` and ``T_cyan`` channels
    (the spectrum on the tracer's grid, or equal shares of the monochromatic passes),
    represented by :func:`.screen.spectral_samples`.

    Returns
    -------
    dict
        ``"red"``, ``"cyan"``: ``(wavelengths, weights)``, arrays of shape (K,), metres.
    """
    from . import spectra
    from .screen import spectral_samples

    wl, p = _photon_spectrum(params, wavelength_grid)
    if channels is not None and names is not None:
        tab = np.asarray(channels, dtype=float)
        t = {k: tab[list(names).index(k)] for k in ("red", "cyan")}
    else:
        t = {"red": (params.filter_red or spectra.DEFAULT_FILTER_RED)(wl),
             "cyan": (params.filter_cyan or spectra.DEFAULT_FILTER_CYAN)(wl)}
    order = np.argsort(wl)
    return {k: spectral_samples(wl[order], (p * v)[order]) for k, v in t.items()}


def _material_floor(screen, maps, design, result, names):
    """:func:`.screen.material_floor` with the tracer's own spectral weights."""
    from .screen import material_floor

    spec = filter_spectra(result.params,
                          wavelength_grid=getattr(result, "wavelength_grid", None),
                          channels=getattr(result, "channels", None), names=names)
    return material_floor(screen, maps, design, tuple(result.extent),
                          sun_diameter=float(result.params.sun_diameter), spectra=spec)


def _error_figure(arrays, path):
    from .figures import error_figure

    panels = (
        ("intensity_error_target", "intensity - target (units of I)", "RdBu_r"),
        ("intensity_error_design", "intensity - design (units of I)", "RdBu_r"),
        ("disparity_error_target", "disparity - target (fraction of range)", "PuOr_r"),
        ("disparity_error_design", "disparity - design (fraction of range)", "PuOr_r"),
    )
    img = error_figure([(arrays[key], title, cmap) for key, title, cmap in panels])
    col.write_png(path, img.astype(float) / 255.0)


def write_outputs(folder, images, arrays, metrics, screen_image=None) -> dict:
    """Write the pictures, arrays and ``metrics.json`` into ``folder`` (must exist).

    Returns
    -------
    dict
        File name → size in bytes.
    """
    from concurrent.futures import ThreadPoolExecutor

    folder = Path(folder)
    # the pictures are encoded side by side in threads (Pillow's encoders and zlib
    # release the GIL) while this thread writes the arrays: each file's bytes are what a
    # serial writer makes
    with ThreadPoolExecutor(max_workers=_WRITERS) as pool:
        done = [pool.submit(col.write_gif, folder / "parallax.gif", images["parallax_frames"],
                            duration_s=GIF_FRAME_S)]
        if "screen_perceived_disparity" in arrays:
            from .screen import depth_figure

            done.append(pool.submit(depth_figure, arrays, folder / "screen_depth.png"))
        done.append(pool.submit(_error_figure, arrays, folder / "error_maps.png"))
        done += [pool.submit(col.write_png, folder / f"{k}.png", images[k])
                 for k in ("caustic", "view_red", "view_cyan", "anaglyph")]
        for name, v in arrays.items():
            np.save(folder / f"{name}.npy", np.asarray(v, dtype=np.float64))
        if screen_image is not None:
            np.save(folder / "screen_image.npy", np.asarray(screen_image, dtype=np.float32))
        # "package" marks the folder as this tool's (_atomic.written_by_this_tool)
        record = {"package": {"name": PACKAGE_NAME, "version": __version__}, **metrics}
        (folder / "metrics.json").write_text(
            json.dumps(record, indent=2, allow_nan=False) + "\n")
        for job in done:
            job.result()  # a writer's error, raised here
    return {p.name: p.stat().st_size for p in sorted(folder.iterdir())}


def _prepare(lens, params):
    from ..exchange.lens_folder import as_lens_folder
    from .parameters import SimulationParameters

    lens = as_lens_folder(lens)
    if lens.geometry is None:
        raise InputError(f"the lens of {lens.path} has no geometry to trace; design it again")
    if params is None:
        params = SimulationParameters()
    if not isinstance(params, SimulationParameters):
        raise InputError(f"params must be SimulationParameters, got {type(params).__name__}")
    z_h = float(lens.design.screen_distance)
    screens = params.screen_distances or default_screen_distances(z_h)
    params = params.replace(screen_distances=with_design_screen(screens, z_h))
    return lens, params


def trace_lens(design, geometry, params, *, outline="as_designed", progress=False,
               scheduler=None, unit_photons=None, eta=None):
    """Trace one outline of a lens and analyse it (no files).

    Parameters
    ----------
    design : LensDesign
    geometry : LensGeometry
        The rows to trace (designed or as-fabricated).
    params : SimulationParameters
        With the screens set (see :func:`simulate`).
    outline : str
        Recorded as ``metrics["outline"]``.
    progress, scheduler, unit_photons, eta :
        As for :func:`simulate`.

    Returns
    -------
    images, arrays, metrics, screen_image
        As :func:`analyse`, plus the design screen's binned energies (Hs, Ws, C).
    """
    from .tracer import TraceLens, trace

    lens = TraceLens.from_design(design, geometry)
    if scheduler is None:
        result = trace(lens, params, progress=progress, eta=eta)
    else:
        from . import cluster

        client = cluster.connect(scheduler) if isinstance(scheduler, str) else scheduler
        try:
            result = cluster.trace_units(
                lens, params, client=client, unit=unit_photons or cluster.DEFAULT_UNIT_PHOTONS)
        finally:
            if client is not scheduler:
                client.close()
    images, arrays, metrics = analyse(result, design, geometry)
    metrics = {"outline": outline, **metrics}
    s = int(metrics["screens"]["design_index"])
    return images, arrays, metrics, np.asarray(result.images)[s]


#: Metrics that :func:`compare_outlines` sets side by side.
COMPARED_METRICS = (
    "light_throughput",
    "direct_fraction",
    "stray_light_fraction",
    "intensity_correlation",
    "intensity_correlation_target",
    "intensity_error_target",
    "disparity_error_mean_percent_of_range",
    "disparity_error_mean_percent_of_range_target",
    "disparity_valid_fraction",
)


def _comparison(first, second):
    out = {}
    for m in (first, second):
        out[m["outline"]] = {k: m.get(k) for k in COMPARED_METRICS}
    return out


def compare_outlines(lens_dir, params=None, *, progress=False) -> dict:
    """Trace a lens as designed and as fabricated, with the same photons; no files.

    Parameters
    ----------
    lens_dir : str, Path or LensFolder
        A lens folder with an as-fabricated outline, or what
        :func:`~anaglyph_caustics.exchange.lens_folder.read_lens_folder` read from one.
    params : SimulationParameters, optional

    Returns
    -------
    dict
        ``"as_fabricated"`` and ``"as_designed"``: the full metrics of each trace (as in
        ``metrics.json``); ``"comparison"``: :data:`COMPARED_METRICS` of both side by side.

    Raises
    ------
    InputError
        A lens without an as-fabricated outline.
    """
    lens, params = _prepare(lens_dir, params)
    design, geometry, fab = lens.design, lens.geometry, lens.as_fabricated
    select_outline("as-fabricated", geometry, fab)
    out = {}
    for name, geo in (("as_fabricated", fab), ("as_designed", geometry)):
        out[name] = trace_lens(design, geo, params, outline=name, progress=progress)[2]
    out["comparison"] = _comparison(out["as_fabricated"], out["as_designed"])
    return out


def simulate(lens_dir, params=None, *, progress: bool = False, scheduler=None,
             unit_photons: int | None = None, eta=None, compare: bool = False) -> dict:
    """Photon-trace a lens folder and write ``lens_dir/simulation/`` atomically.

    Parameters
    ----------
    lens_dir : str, Path or LensFolder
        A folder written by the design stage (``lens.json`` with a geometry section), or
        what :func:`~anaglyph_caustics.exchange.lens_folder.read_lens_folder` read from
        one (:meth:`anaglyph_caustics.Lens.simulate` passes its own, read once).
    params : SimulationParameters, optional
        Defaults: :class:`SimulationParameters` with the 9 default screens
        (:func:`default_screen_distances`). Its ``outline`` picks the rows traced
        (:func:`select_outline`: the as-fabricated ones when the lens has them).
    progress : bool
        Show the tracer's progress bar.
    scheduler : str or distributed.Client, optional
        Trace on a Dask cluster: the scheduler's address (``tcp://host:8786``) or a
        client; the photons go out in units of ``unit_photons``
        (:mod:`.cluster`). The result does not depend on where the units ran.
    unit_photons : int, optional
        Photons per unit of work on the cluster (default
        :data:`.cluster.DEFAULT_UNIT_PHOTONS`).
    eta : callable, optional
        Called with the estimated seconds of tracing left after the first batch (see
        :func:`~anaglyph_caustics.simulation.tracer.trace`).
    compare : bool
        Also trace the other outline of a lens that has both, with the same photons, into
        ``simulation-as-designed/`` (or ``simulation-as-fabricated/``, see
        :data:`COMPARISON_FOLDER`); both ``metrics.json`` then hold ``"comparison"``:
        :data:`COMPARED_METRICS` of the two outlines side by side. Without an
        as-fabricated outline there is nothing to compare, and only ``simulation/`` is
        written.

    Returns
    -------
    dict
        The metrics written to ``metrics.json`` (``"outline"``: ``"as_fabricated"`` or
        ``"as_designed"``), plus ``"files"`` (name → bytes) and ``"folder"``, and with
        ``compare``, ``"compared_folder"``.

    Raises
    ------
    InputError
        Missing or broken lens folder, a lens folder that cannot be written (checked
        before any photon is traced), or bad parameters.
    """
    from .._atomic import atomic_folder, written_by_this_tool

    lens, params = _prepare(lens_dir, params)
    lens_dir = lens.path
    design, geometry, fab = lens.design, lens.geometry, lens.as_fabricated
    name, geo = select_outline(params.outline, geometry, fab)
    how = dict(progress=progress, scheduler=scheduler, unit_photons=unit_photons, eta=eta)
    out = Path(lens_dir) / "simulation"
    compared = None
    # the temporary folder is made before the tracing, so that a lens folder that cannot
    # be written is reported at once, and a simulation/ folder that appears or changes
    # meanwhile is not replaced
    with atomic_folder(out, overwrite=True) as tmp:
        images, arrays, metrics, screen = trace_lens(design, geo, params, outline=name, **how)
        if compare and fab is not None:
            other, other_geo = (("as_designed", geometry) if name == "as_fabricated"
                                else ("as_fabricated", fab))
            o_images, o_arrays, o_metrics, o_screen = trace_lens(
                design, other_geo, params, outline=other, **how)
            both = _comparison(metrics, o_metrics)
            metrics["comparison"] = both
            o_metrics["comparison"] = both
            compared = write_simulation_folder(lens_dir, o_images, o_arrays, o_metrics,
                                               screen_image=o_screen,
                                               folder=COMPARISON_FOLDER[other])["folder"]
        files = write_outputs(tmp, images, arrays, metrics, screen_image=screen)
    result = {**metrics, "files": files, "folder": str(out)}
    if compared is not None:
        result["compared_folder"] = compared
    else:
        import shutil

        for stale in COMPARISON_FOLDER.values():  # the comparison of an earlier run
            old = Path(lens_dir) / stale
            if old.is_dir() and written_by_this_tool(old):
                shutil.rmtree(old)
    return result


def write_simulation_folder(lens_dir, images, arrays, metrics, screen_image=None, *,
                            folder="simulation") -> dict:
    """Write ``lens_dir/simulation/`` (or ``lens_dir/<folder>``) atomically (module notes).

    The files go into a temporary folder inside ``lens_dir`` that is renamed to
    ``simulation`` only when all are written; an existing ``simulation/`` is kept if
    anything fails and replaced only at the end.

    Returns
    -------
    dict
        ``metrics`` plus ``"files"`` (name → bytes) and ``"folder"``.
    """
    from .._atomic import atomic_folder

    out = Path(lens_dir) / folder
    with atomic_folder(out, overwrite=True) as tmp:
        files = write_outputs(tmp, images, arrays, metrics, screen_image=screen_image)
    return {**metrics, "files": files, "folder": str(out)}
