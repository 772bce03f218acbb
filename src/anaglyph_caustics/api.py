"""The Python API: the same steps as the command line, as functions.

Each function mirrors one command of ``anaglyph-caustics``:

==================  =====================================================================
:func:`design_lens`  ``design``: inputs → prisms → row outlines → lens folder with
                     ``lens.json``, ``preview.png``, the relaxation history, every
                     fabrication file and ``run.json`` (all parameters, command, version)
:func:`simulate`     ``simulate``: photon-trace a lens folder into ``simulation/``
:func:`report`       ``report``: write ``report.html`` into a lens folder
:func:`sweep`        ``sweep``: the S × ω^l parameter study of the paper's Fig. 14
:func:`demo`         ``demo``: design + fabrication files + simulation + report in one go
:func:`refine`       ``refine``: design a lens folder again, refined against its traced caustic
==================  =====================================================================

All lengths are metres and angles radians (the parameter dataclasses); the command line
converts from the millimetres and degrees that users type. Every folder is written
atomically (:func:`anaglyph_caustics._atomic.atomic_folder`).

Example
-------
>>> from anaglyph_caustics import api
>>> lens = api.design_lens(example="circle", out="circle-lens")   # doctest: +SKIP
>>> api.simulate(lens)                                             # doctest: +SKIP
>>> api.report(lens)                                               # doctest: +SKIP
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._atomic import atomic_folder
from ._jsonutil import jsonable
from .errors import InputError
from .exchange.lens_folder import RUN_FILE  # the record of how a lens folder was made
from .parameters import DesignParameters
from .stages import Stages

if TYPE_CHECKING:  # the types of the signatures, imported only for type checkers
    import os
    from collections.abc import Callable, Sequence

    import numpy.typing as npt

    from .exchange.layout import FabricationParameters
    from .geometry.parameters import GeometryParameters
    from .postprocess import PostprocessParameters
    from .process import FabricationProcess
    from .record_types import SimulationMetrics
    from .refine import RefineParameters
    from .scene import Camera, SceneParameters
    from .simulation.parameters import SimulationParameters
    from .stereo import StereoParameters

    #: A file or folder argument.
    PathArg = str | os.PathLike[str]
    #: An input image: a file, or an array.
    ImageArg = str | os.PathLike[str] | npt.ArrayLike

__all__ = [
    "design_lens",
    "simulate",
    "report",
    "sweep",
    "demo",
    "refine",
    "list_examples",
    "Stages",
    "DEMO_WIDTH",
    "DEMO_PHOTONS",
    "DEMO_FILL_WEIGHT",
    "RUN_FILE",
]

#: Default image width of the demo, pixels (chosen so the whole demo fits in 2 minutes on
#: a 2-core machine; see ``benchmarks/bench_demo.py``).
DEMO_WIDTH = 200
#: Default photon count of the demo's simulation, traced with importance-sampled emission
#: (:data:`DEMO_FILL_WEIGHT`): 8 M photons give the direct light on the screen about the
#: noise of 60 M uniformly emitted ones (``benchmarks/bench_noise.py``), and the
#: facet-labelled disparity is measured on 97 % of the lit pixels, as at 60 M uniform.
DEMO_PHOTONS = 8_000_000
#: Default ``SimulationParameters.fill_weight`` of the demo: the zigzag fill, whose photons
#: mostly go back up, gets 0.03 times the photon density of the facets, each photon
#: carrying 1/0.03 of the energy, so the pictures keep their expectation (the ghost light
#: included: 0.43 M photons reach the screen as ghosts against 0.51 M of 60 M uniform
#: ones, those from the fill 33 times as bright, so it is grainier; docs/simulation.md).
DEMO_FILL_WEIGHT = 0.03
#: Relaxation history file in the lens folder.
HISTORY_FILE = "history.json"


def _version() -> str:
    from ._version import __version__

    return __version__


def _stages(stages):
    return stages if stages is not None else Stages()


def list_examples() -> dict[str, str]:
    """Return the built-in examples: name → one-line description.

    Examples
    --------
    >>> from anaglyph_caustics import api
    >>> sorted(api.list_examples())
    ['circle', 'motorcycle', 'planes', 'shapes']
    """
    from . import examples

    return dict(examples.EXAMPLES)


def _jsonable(obj):
    """JSON-ready values for run records (arrays above 64 elements summarised by shape)."""
    return jsonable(obj, max_array_size=64)


def _param_dict(p):
    return None if p is None else _jsonable(p.to_dict() if hasattr(p, "to_dict") else p)


def _write_json(path, data):
    Path(path).write_text(json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def _save_input_images(folder: Path, intensity, cue, maps=None):
    """Keep the arrays the design used, so the folder reproduces the run on its own."""
    d = folder / "inputs"
    d.mkdir()
    np.save(d / "intensity.npy", np.asarray(intensity, dtype=np.float32))
    np.save(d / "cue.npy", np.asarray(cue, dtype=np.float32))
    for name, arr in (maps or {}).items():  # stereo confidence, scene coverage, ...
        np.save(d / f"{name}.npy", np.asarray(arr, dtype=np.float32))


def _process_grid(params, inten, cue, process, caustic_width):
    """Resample the inputs to the rows a process allows; the design parameters to match."""
    from .constrained import process_grid, resample_to_grid
    from .parameters import Setup

    s = params.setup
    if caustic_width is None:
        caustic_width = s.pixel_size * inten.shape[1]
    rows, cols, p_s, row_h = process_grid(inten.shape, process, caustic_width=caustic_width)
    if params.occlusion == "background":  # §6.3's layer: two lens rows per image row
        rows, row_h = max(1, rows // 2), 2.0 * row_h
    inten, cue = resample_to_grid(inten, cue, rows, cols)
    return params.replace(setup=Setup(s.screen_distance, p_s, row_h)), inten, cue


def _write_lens(folder, intensity, disparity, example, width, params, cue_kind, geometry,
                fabrication, formats, stages, command, example_pixel_size=True,
                postprocess=None, sources=None, process=None, caustic_width=None,
                refine=None, refine_simulation=None, beside_files=None):
    """Design a lens and write its files into the existing (temporary) ``folder``.

    With ``beside_files`` (the demo's simulation), the fabrication files are written in a
    worker thread (their kernels and deflating run without the GIL) while this thread
    draws the preview and runs ``beside_files(folder)`` on the folder with a
    ``lens.json`` that has no record of the files yet; the final ``lens.json`` (the same
    bytes as without the thread) and ``run.json`` follow once both are done. Without it,
    or for a lens of more than :data:`BESIDE_MAX_VERTICES` outline vertices, the stages
    run one after the other.
    """
    folder = Path(folder)
    params = params if params is not None else DesignParameters()
    with stages.stage("read inputs"):
        from .inputs import example_parameters, resolve_inputs

        res = resolve_inputs(intensity, disparity, example=example, width=width,
                             cue_kind=cue_kind, **(sources or {}))
        inten, cue, source, cue_kind = res.intensity, res.cue, res.source, res.cue_kind
        if example is not None or sources:  # a made-up image: as wide as the screen distance
            params = example_parameters(params, inten, keep_pixel_size=not example_pixel_size)
        if process is not None:
            params, inten, cue = _process_grid(params, inten, cue, process, caustic_width)
        elif caustic_width is not None:
            raise InputError("--caustic-width-mm needs a fabrication process; add --process")
        from .geometry import GeometryParameters
        from .limits import design_memory

        rows = inten.shape[0] * (2 if params.occlusion == "background" else 1)  # + the layer
        design_memory((rows, inten.shape[1]), params,
                      geometry if geometry is not None else GeometryParameters())
        _save_input_images(folder, inten, cue, res.maps)
    with stages.stage("design"):
        from . import design as design_mod

        des = design_mod.design(inten, cue, params, cue_kind=cue_kind)
    pp_report = None
    if postprocess is not None:
        with stages.stage("post-processing"):
            from . import postprocess as pp_mod

            des, pp_report = pp_mod.postprocess(des, postprocess)
    from . import geometry as geometry_mod

    gparams = geometry if geometry is not None else geometry_mod.GeometryParameters()
    constrained_report = None
    if process is not None:
        with stages.stage("constrained design"):
            from .constrained import constrain

            gparams = gparams.for_process(process)
            des, constrained_report = constrain(des, process, alignment=gparams.alignment)
    with stages.stage("geometry"):

        def build(d):  # the one design → geometry step; the refinement calls it too
            return geometry_mod.build_geometry(d, gparams)

        geom = build(des)
    refinement = None
    if refine is not None:
        with stages.stage("refinement"):
            refinement = _refine_design(des, geom, build, postprocess, refine,
                                        refine_simulation, stages, process, gparams)
            des, geom = refinement.design, refinement.geometry
    as_fab = None
    if process is not None and not process.is_ideal:
        with stages.stage("as-fabricated outline"):
            as_fab = geometry_mod.as_fabricated(geom, process)
    from .exchange import lens_json, preview, write_fabrication_files

    def lens_record(fab):
        extra = {
            "fabrication": _jsonable(fab),
            "fabrication_parameters": _param_dict(fabrication),
            "source": source,
            "cue_kind": cue_kind,
        }
        if pp_report is not None:
            extra["postprocess"] = _jsonable(pp_report)
        if process is not None:
            extra["process"] = process.to_dict()
            extra["constrained_design"] = _jsonable(constrained_report)
        if refinement is not None:
            extra["refinement"] = refinement_record
        return extra

    refinement_record = None
    if refinement is not None:
        refinement_record = _write_refinement(folder, refinement, refine, refine_simulation)

    def files():
        with stages.stage("fabrication files"):
            return write_fabrication_files(geom, folder, params=fabrication, formats=formats,
                                           density=des.params.material.density,
                                           process=process)

    def beside():
        with stages.stage("preview"):
            preview.write_preview(des, folder / "preview.png")
            lens_json.write_history(des, folder / HISTORY_FILE)
        if beside_files is not None:  # it reads the lens folder: lens.json without the files
            with stages.stage("lens.json"):
                lens_json.write_lens_json(folder / "lens.json", des, geom,
                                          extra=lens_record(None), as_fabricated=as_fab)
            beside_files(folder)

    if (beside_files is not None
            and sum(len(r.vertices) for r in geom.rows) <= BESIDE_MAX_VERTICES):
        fab = _beside_thread(files, beside)
    else:  # design (whose mesh writers use both cores already) or a large lens
        fab = files()
        beside()
    with stages.stage("lens.json"):
        lens_json.write_lens_json(folder / "lens.json", des, geom, extra=lens_record(fab),
                                  as_fabricated=as_fab, reuse_sidecar=beside_files is not None)
        run = {
            "package": "anaglyph-caustics",
            "version": _version(),
            "python": platform.python_version(),
            "command": list(command) if command is not None else None,
            "source": source,
            "cue_kind": cue_kind,
            "parameters": {
                "design": _param_dict(params),
                "geometry": _param_dict(gparams),
                "postprocess": _param_dict(postprocess),
                "process": _param_dict(process),
                "caustic_width_m": caustic_width,
                "refine": _param_dict(refine),
                "refine_simulation": _param_dict(refine_simulation),
                "fabrication": _param_dict(fabrication),
                "formats": list(formats) if formats is not None else None,
            },
            "fabrication": _jsonable(fab),
            "stage_seconds": dict(stages.times),
        }
        _write_json(folder / RUN_FILE, run)
    return des, geom, fab


#: Outline vertices of the largest lens whose fabrication files the demo writes in a
#: thread beside the preview and the simulation (the 200-px demo lens has 277,078). The
#: solid takes 0.5–1 kB of memory per vertex while it is built and written (0.78 GB at
#: peak for the 400-px motorcycle's 813,218), so a larger lens does one after the other.
BESIDE_MAX_VERTICES = 500_000


def _beside_thread(work, beside):
    """Run ``work()`` in a worker thread while this thread runs ``beside()``.

    Returns ``work``'s result once both are done. An error of either is raised after
    both have stopped (``beside``'s first), so that nothing writes into a folder that is
    being removed. ``work`` must launch no parallel numba kernel: the workqueue threading
    layer takes one parallel launch at a time.
    """
    from concurrent.futures import ThreadPoolExecutor, wait

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="fabrication") as pool:
        job = pool.submit(work)
        try:
            beside()
        except BaseException:
            job.cancel()
            wait([job])  # its own error, if any, is secondary to this one
            raise
        return job.result()


#: Folder of the traced refinement's records inside a lens folder.
REFINEMENT_DIR = "refinement"


def _refine_design(des, geom, build, postprocess, refine, simulation, stages, process=None,
                   gparams=None):
    """Run :func:`anaglyph_caustics.refine.refine` through this module's one design path.

    ``build(design) -> LensGeometry`` is :func:`_write_lens`'s own geometry step and the
    redesign applies the same post-processing and fabrication constraints, so what is
    refined is what is written.
    """
    from . import design as design_mod
    from . import refine as refine_mod

    def redesign(targets):
        d = design_mod.design_from_targets(targets, des.params)
        if postprocess is not None:
            from . import postprocess as pp_mod

            d, _ = pp_mod.postprocess(d, postprocess)
        if process is not None:
            from .constrained import constrain

            d, _ = constrain(d, process, alignment=gparams.alignment)
        return d

    traced = None
    if process is not None and not process.is_ideal:  # refine the lens as it will be cut
        from . import geometry as geometry_mod

        def traced(g):
            return geometry_mod.as_fabricated(g, process)

    return refine_mod.refine(des, build_geometry=build, params=refine, simulation=simulation,
                             redesign=redesign, geometry=geom, echo=stages.echo,
                             traced_outline=traced)


def _write_refinement(folder, refinement, refine, simulation) -> dict:
    """Write ``refinement/`` (every round, the final aims, error against round)."""
    from . import refine as refine_mod

    d = Path(folder) / REFINEMENT_DIR
    d.mkdir()
    record = {
        "parameters": _param_dict(refine),
        "simulation": _param_dict(simulation),
        "stopped": refinement.stopped,
        "rounds": refinement.rounds,
        "aims": "aims.npz: the intensity, disparity and parallax the final design was "
                "relaxed for, and landing_x, where each prism's light was aimed (metres; "
                "the true targets and the pixel centres are lens.json's)",
    }
    Path(d / "refinement.json").write_text(
        json.dumps(jsonable(record), indent=2, allow_nan=False) + "\n")
    aims: dict[str, Any] = {k: np.asarray(v, float) for k, v in refinement.aims.items()}
    np.savez(d / "aims.npz", **aims)
    refine_mod.error_figure(refinement.rounds, d / "error_vs_round.png")
    last = refinement.rounds[-1] if refinement.rounds else {}
    kept = next((r["round"] for r in refinement.rounds if r.get("kept")), None)
    return {"rounds": len(refinement.rounds), "stopped": refinement.stopped,
            "kept_round": kept,
            "last_traced_disparity_error": last.get("disparity_error"),
            "last_traced_intensity_error": last.get("intensity_error"),
            "folder": REFINEMENT_DIR}


def design_lens(intensity: ImageArg | None = None, disparity: ImageArg | None = None, *,
                example: str | None = None, width: int | None = None, out: PathArg,
                params: DesignParameters | None = None, cue_kind: str | None = None,
                geometry: GeometryParameters | None = None,
                fabrication: FabricationParameters | None = None,
                formats: Sequence[str] | None = None, overwrite: bool = False,
                progress: bool = False, stages: Stages | None = None,
                command: Sequence[str] | None = None, example_pixel_size: bool = True,
                postprocess: PostprocessParameters | None = None,
                stereo: tuple[ImageArg, ImageArg] | None = None, scene: object = None,
                camera: Camera | None = None, stereo_params: StereoParameters | None = None,
                scene_params: SceneParameters | None = None,
                process: FabricationProcess | None = None, caustic_width: float | None = None,
                refine: RefineParameters | None = None,
                refine_simulation: SimulationParameters | None = None) -> Path:
    """Design a lens and write its folder (the ``design`` command).

    Parameters
    ----------
    intensity, disparity : str or Path, optional
        Input images (PNG/TIFF 8/16 bit, ``.npy``; the disparity also ``.pfm``), same size.
    example : str, optional
        A built-in example instead of the two files (see :func:`list_examples`).
    width : int, optional
        Width in pixels an example is resized to (examples only).
    out : str or Path
        The lens folder to write.
    params : DesignParameters, optional
        Design parameters (default :class:`~anaglyph_caustics.parameters.DesignParameters()`).
    cue_kind : {"disparity", "depth", "parallax"}, optional
        What the second image holds (default ``"disparity"``, or the example's own kind).
    geometry : GeometryParameters, optional
        Row-outline parameters (profile, alignment, fill).
    fabrication : FabricationParameters, optional
        Sheet layout, kerf, bolt holes.
    postprocess : PostprocessParameters, optional
        Apply the fabrication post-processing of §5 (Fig. 11a/b, dark-pixel merging) to the
        relaxed design before the geometry; its report goes into ``lens.json``.
    formats : sequence of str, optional
        Fabrication files to write (default: ``fabrication.formats``, svg, dxf, stl and
        3mf; ply and obj on request).
    overwrite : bool
        Replace an existing folder (only once the new one is complete).
    progress : bool
        Print stage lines on stderr.
    stages : Stages, optional
        Collects the time of each stage (the CLI passes its progress display).
    command : sequence of str, optional
        The command line to record in ``run.json``.
    example_pixel_size : bool
        For an example, a stereo pair or a scene whose pixel size was left at the default
        (1 mm), use ``screen_distance / width`` instead, so the caustic is as wide as the
        screen distance (the paper's rule of thumb, §6.1).
    stereo : tuple of two paths or arrays, optional
        A stereo pair (LEFT, RIGHT) instead of the two images: the left view is the
        intensity, its estimated disparity the cue (:mod:`anaglyph_caustics.stereo`);
        ``width`` resizes the result.
    scene : str, Path or trimesh.Trimesh, optional
        A 3-D model file or a built-in scene name instead of the two images: its shaded
        intensity and depth map are rendered (:mod:`anaglyph_caustics.scene`) at
        ``width`` pixels (default 200).
    camera : Camera, optional
        The scene's camera.
    stereo_params : StereoParameters, optional
        Stereo matcher settings.
    scene_params : SceneParameters, optional
        Scene render settings (light, ambient, aspect).
    process : FabricationProcess, optional
        Design for this process (:mod:`anaglyph_caustics.process`): the image is
        resampled to rows as high as the process's sheet, the design is constrained
        (:func:`anaglyph_caustics.constrained.constrain`) and the geometry fitted to the
        tool (:meth:`GeometryParameters.for_process`). ``None``: the ideal lens.
    caustic_width : float, optional
        Width of the caustic on the wall with a process, metres (default: the pixel size
        times the image width).
    refine : RefineParameters, optional
        Refine the design against its traced caustic (:mod:`anaglyph_caustics.refine`)
        before writing it; the rounds go into ``refinement/``.
    refine_simulation : SimulationParameters, optional
        Sun, spectrum, filters of the refinement's traces.

    Returns
    -------
    Path
        The lens folder.

    Raises
    ------
    InputError
        Missing or unreadable inputs, images of different sizes, invalid values, an
        unreachable disparity, impossible parameters, an existing folder without
        ``overwrite``. Nothing is left behind.

    Examples
    --------
    A small lens from the built-in circle example, with its SVG cutting file only:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from anaglyph_caustics import api
    >>> tmp = Path(tempfile.mkdtemp())
    >>> lens = api.design_lens(example="circle", width=16, out=tmp / "circle",
    ...                        formats=("svg",))
    >>> sorted(p.name for p in lens.iterdir())
    ['history.json', 'inputs', 'lens.json', 'lens.npz', 'preview.png', 'rows.svg', 'run.json']
    """
    if stages is None:
        stages = Stages(echo=(lambda s: print(s, file=sys.stderr)) if progress else None)
    sources = _sources(stereo, scene, camera, stereo_params, scene_params)
    out = Path(out)
    with atomic_folder(out, overwrite=overwrite, inputs=(intensity, disparity)) as tmp:
        _write_lens(tmp, intensity, disparity, example, width, params, cue_kind, geometry,
                    fabrication, formats, stages, command, example_pixel_size, postprocess,
                    sources, process, caustic_width, refine, refine_simulation)
    return out


def _sources(stereo, scene, camera, stereo_params, scene_params):
    """Collect the stereo/scene arguments of :func:`inputs.resolve_inputs` that were given."""
    kw = {"stereo": stereo, "scene": scene, "camera": camera, "stereo_params": stereo_params,
          "scene_params": scene_params}
    return {k: v for k, v in kw.items() if v is not None}


def refine(lens_dir: PathArg, *, params: RefineParameters | None = None,
           simulation: SimulationParameters | None = None, stages: Stages | None = None,
           command: Sequence[str] | None = None) -> Path:
    """Refine a lens folder against its traced caustic (the ``refine`` command).

    The folder is designed again from its own ``inputs/`` and the parameters recorded in
    ``run.json`` (design, geometry, post-processing, fabrication), through the same path
    as :func:`design_lens`, with the traced refinement between the geometry and the
    files; the folder is replaced atomically (a simulation or report in it, which would
    describe the old lens, is not kept).

    Parameters
    ----------
    lens_dir : str or Path
        A folder written by :func:`design_lens`.
    params : RefineParameters, optional
        Rounds, photons per round, seed.
    simulation : SimulationParameters, optional
        Sun, spectrum, filters of the traces (default: those of the folder's
        simulation, if any, else the defaults).

    Returns
    -------
    Path
        The folder.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from anaglyph_caustics import api
    >>> from anaglyph_caustics.refine import RefineParameters
    >>> lens = api.design_lens(example="circle", width=16, out=Path(tempfile.mkdtemp()) / "c",
    ...                        formats=())
    >>> lens = api.refine(lens, params=RefineParameters(rounds=1, photons=20_000))
    >>> sorted(p.name for p in (lens / "refinement").iterdir())
    ['aims.npz', 'error_vs_round.png', 'refinement.json']
    """
    from . import refine as refine_mod
    from .exchange.layout import FabricationParameters
    from .exchange.lens_folder import (
        check_lens_folder,
        read_run_record,
        read_simulation_metrics,
    )
    from .geometry import GeometryParameters
    from .postprocess import PostprocessParameters
    from .process import FabricationProcess

    p = check_lens_folder(lens_dir)
    run = read_run_record(p, required=True)
    try:
        rp = run["parameters"]
        dparams = DesignParameters.from_dict(rp["design"])
        gparams = GeometryParameters.from_dict(rp["geometry"])
        pp = rp.get("postprocess")
        pparams = None if pp is None else PostprocessParameters.from_dict(pp)
        fp = rp.get("fabrication")
        fkw: dict[str, Any] = {} if fp is None else {
            k: (tuple(v) if isinstance(v, list) else v) for k, v in fp.items()}
        fparams = None if fp is None else FabricationParameters(**fkw)
        formats = rp.get("formats")
        proc = rp.get("process")
        process = None if proc is None else FabricationProcess.from_dict(proc)
        cue_kind = run.get("cue_kind") or "disparity"
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{p / RUN_FILE} lacks the parameters ({exc}); design "
                         "the lens again with this version") from exc
    inputs = [p / "inputs" / "intensity.npy", p / "inputs" / "cue.npy"]
    for f in inputs:
        if not f.is_file():
            raise InputError(f"{f} is missing; design the lens again so that its folder "
                             "holds its inputs")
    if simulation is None:
        from .simulation import SimulationParameters

        try:  # the settings of the folder's own simulation, if it has a readable one
            m = read_simulation_metrics(p)
            simulation = None if m is None else SimulationParameters.from_dict(m["parameters"])
        except (InputError, ValueError, KeyError, TypeError):
            simulation = None
    params = params if params is not None else refine_mod.RefineParameters()
    stages = _stages(stages)
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(prefix=".refine-inputs-", dir=p.parent) as keep:
        # the inputs are read from a copy: the folder itself is replaced at the end
        src = [Path(shutil.copy2(f, Path(keep) / f.name)) for f in inputs]
        with atomic_folder(p, overwrite=True) as tmp:
            _write_lens(tmp, src[0], src[1], None, None, dparams, cue_kind, gparams, fparams,
                        formats, stages, command, False, pparams, process=process,
                        refine=params, refine_simulation=simulation)
            # record the folder's own inputs as the source, not the copy read above
            for name in (RUN_FILE, "lens.json"):
                f = Path(tmp) / name
                f.write_text(f.read_text(encoding="utf-8").replace(
                    str(Path(keep).absolute()), str((p / "inputs").absolute())),
                    encoding="utf-8")
    return p


def simulate(lens_dir: PathArg, params: SimulationParameters | None = None, *,
             progress: bool = False, stages: Stages | None = None,
             tilts: Sequence[float] | None = None, scheduler: object = None,
             unit_photons: int | None = None, eta: Callable[[float], object] | None = None,
             compare: bool = False) -> SimulationMetrics:
    """Photon-trace a lens folder (the ``simulate`` command).

    Parameters
    ----------
    lens_dir : str or Path
        A folder written by :func:`design_lens`.
    params : SimulationParameters, optional
        Photons, seed, sun, spectrum, screens.
    progress : bool
        Show the tracer's progress bar.
    stages : Stages, optional
        Collects the stage time.
    tilts : sequence of float, optional
        Also trace the lens under these tilts, radians, and write ``lens_dir/tilt/``
        (rotation parallax, §3.1; :func:`anaglyph_caustics.simulation.tilt.simulate_tilts`).
    scheduler : str or distributed.Client, optional
        Trace on a Dask cluster (address ``tcp://host:8786`` or a client), in units of
        ``unit_photons`` photons; see ``simulation.cluster``.
    unit_photons : int, optional
        Photons per unit of work on the cluster.
    eta : callable, optional
        Called with the estimated seconds of tracing left after the first batch.
    compare : bool
        Also trace the lens's other outline (as designed / as fabricated) into a second
        folder (see :func:`anaglyph_caustics.simulation.run.simulate`).

    Returns
    -------
    SimulationMetrics
        The metrics also written to ``lens_dir/simulation/metrics.json`` (with ``"tilt"``,
        the summary of ``tilt/tilt.json``, when ``tilts`` are given).

    Notes
    -----
    The same as ``Lens.load(lens_dir).simulate(params, ...)``
    (:meth:`anaglyph_caustics.Lens.simulate`).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from anaglyph_caustics import api
    >>> from anaglyph_caustics.simulation import SimulationParameters
    >>> lens = api.design_lens(example="circle", width=16, out=Path(tempfile.mkdtemp()) / "c",
    ...                        formats=())
    >>> metrics = api.simulate(lens, SimulationParameters(photons=20_000, seed=1))
    >>> metrics["photons"]["emitted"], 0 < metrics["light_throughput"] <= 1
    (20000, True)
    >>> (lens / "simulation" / "metrics.json").is_file()
    True
    """
    from .lens import Lens

    return Lens.load(lens_dir).simulate(params, progress=progress, tilts=tilts,
                                        scheduler=scheduler, unit_photons=unit_photons,
                                        eta=eta, compare=compare, stages=stages)


def report(lens_dir: PathArg, *, stages: Stages | None = None) -> Path:
    """Write ``report.html`` into a lens folder (the ``report`` command); returns its path.

    Notes
    -----
    The same as ``Lens.load(lens_dir).report(stages=stages)``
    (:meth:`anaglyph_caustics.Lens.report`).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from anaglyph_caustics import api
    >>> lens = api.design_lens(example="circle", width=16, out=Path(tempfile.mkdtemp()) / "c",
    ...                        formats=())
    >>> api.report(lens).name
    'report.html'
    """
    from .lens import Lens

    return Lens.load(lens_dir).report(stages=stages)


def sweep(lens_dir: PathArg | None = None, *, intensity: ImageArg | None = None,
          disparity: ImageArg | None = None, example: str | None = None,
          width: int | None = None, params: DesignParameters | None = None,
          cue_kind: str | None = None, out: PathArg | None = None,
          overall_intensities: Sequence[float] | None = None,
          error_balances: Sequence[float] | None = None, overwrite: bool = False,
          stages: Stages | None = None, stereo: tuple[ImageArg, ImageArg] | None = None,
          scene: object = None, camera: Camera | None = None,
          stereo_params: StereoParameters | None = None,
          scene_params: SceneParameters | None = None, scheduler: object = None) -> Path:
    """Run the parameter study of Fig. 14: previews over S × ω^l (``sweep`` command).

    Parameters
    ----------
    lens_dir : str or Path, optional
        A lens folder whose design is relaxed again; or give the inputs as for
        :func:`design_lens`.
    out : str or Path, optional
        Output folder (default ``lens_dir/sweep``; required without ``lens_dir``).
    overall_intensities : sequence of float, optional
        Values of S (default 0.5, 1, 1.5, 2).
    error_balances : sequence of float, optional
        Values of ω^l in (0, 1) (default 0.5, 0.8, 0.9, 0.97).
    stereo, scene, camera, stereo_params, scene_params : optional
        Other input sources, as for :func:`design_lens`.
    scheduler : str or distributed.Client, optional
        Run the sweep's cells on a Dask cluster (``simulation.cluster``).

    Returns
    -------
    Path
        The sweep folder with ``sweep.png``, ``sweep_errors.png`` and ``sweep.json``.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> from anaglyph_caustics import api
    >>> lens = api.design_lens(example="circle", width=16, out=Path(tempfile.mkdtemp()) / "c",
    ...                        formats=())
    >>> out = api.sweep(lens, overall_intensities=(1.0, 2.0), error_balances=(0.9,))
    >>> sorted(p.name for p in out.iterdir())
    ['sweep.json', 'sweep.png', 'sweep_errors.png']
    """
    from .report.sweep import run_sweep

    return run_sweep(lens_dir, intensity=intensity, disparity=disparity, example=example,
                     width=width, params=params, cue_kind=cue_kind, out=out,
                     overall_intensities=overall_intensities, error_balances=error_balances,
                     overwrite=overwrite, stages=stages,
                     sources=_sources(stereo, scene, camera, stereo_params, scene_params),
                     **({} if scheduler is None else {"scheduler": scheduler}))


def demo(out: PathArg = "anaglyph-demo", *, example: str | None = "motorcycle",
         intensity: ImageArg | None = None, disparity: ImageArg | None = None,
         width: int | None = None, params: DesignParameters | None = None,
         cue_kind: str | None = None, geometry: GeometryParameters | None = None,
         fabrication: FabricationParameters | None = None,
         formats: Sequence[str] | None = None,
         simulation: SimulationParameters | None = None, overwrite: bool = False,
         progress: bool = False, stages: Stages | None = None,
         command: Sequence[str] | None = None, example_pixel_size: bool = True,
         postprocess: PostprocessParameters | None = None,
         stereo: tuple[ImageArg, ImageArg] | None = None, scene: object = None,
         camera: Camera | None = None, stereo_params: StereoParameters | None = None,
         scene_params: SceneParameters | None = None,
         process: FabricationProcess | None = None, caustic_width: float | None = None,
         refine: RefineParameters | None = None) -> Path:
    """Design, fabrication files, simulation and report in one atomic folder (``demo``).

    Parameters
    ----------
    out : str or Path
        Folder to write (default ``anaglyph-demo``).
    example : str
        Built-in example (default ``motorcycle``); ignored when ``intensity`` and
        ``disparity`` are given.
    width : int, optional
        Example width in pixels (default :data:`DEMO_WIDTH`).
    simulation : SimulationParameters, optional
        Tracer parameters (default: :data:`DEMO_PHOTONS` photons with ``fill_weight``
        :data:`DEMO_FILL_WEIGHT`).
    params : DesignParameters, optional
        Design parameters (default: the defaults with ``intensity_encoding="srgb"``, since
        the demo's pictures are photographs).
    **other
        ``params``, ``cue_kind``, ``geometry``, ``fabrication``, ``postprocess``, ``formats``,
        ``overwrite``, ``progress``, ``stages``, ``command``, ``example_pixel_size``,
        ``stereo``, ``scene``, ``camera``, ``stereo_params``, ``scene_params``,
        ``process``, ``caustic_width``, ``refine``: as for :func:`design_lens` (the
        refinement traces with ``simulation``'s settings).

    Returns
    -------
    Path
        The folder; open ``report.html`` in it first.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from anaglyph_caustics import api
    >>> from anaglyph_caustics.simulation import SimulationParameters
    >>> out = api.demo(Path(tempfile.mkdtemp()) / "demo", example="circle", width=16,
    ...                formats=(), simulation=SimulationParameters(photons=20_000, seed=1))
    >>> [n for n in ("lens.json", "simulation", "report.html") if (out / n).exists()]
    ['lens.json', 'simulation', 'report.html']
    """
    from . import simulation as sim_mod

    sources = _sources(stereo, scene, camera, stereo_params, scene_params)
    if intensity is not None or disparity is not None or sources:
        example = None
    elif width is None:
        width = DEMO_WIDTH
    if simulation is None:
        simulation = sim_mod.SimulationParameters(photons=DEMO_PHOTONS,
                                                  fill_weight=DEMO_FILL_WEIGHT)
    if params is None:  # the demo's pictures are photographs: design for their linear light
        params = DesignParameters(intensity_encoding="srgb")
    if stages is None:
        stages = Stages(echo=(lambda s: print(s, file=sys.stderr)) if progress else None)
    out = Path(out)
    if stereo is not None and width is None:
        width = DEMO_WIDTH
    with atomic_folder(out, overwrite=overwrite,
                       inputs=(intensity, disparity, *(stereo or ()), scene)) as tmp:
        from .lens import Lens

        traced = []

        def simulate(folder):  # beside the fabrication files, which it does not read
            lens = Lens.load(folder)
            lens.simulate(simulation, stages=stages)
            traced.append(lens)

        _write_lens(tmp, intensity, disparity, example, width, params, cue_kind, geometry,
                    fabrication, formats, stages, command, example_pixel_size, postprocess,
                    sources, process, caustic_width, refine,
                    simulation if refine is not None else None, beside_files=simulate)
        lens = traced[0]
        lens._reread_records()  # noqa: SLF001  (lens.json now records the files)
        lens.report(stages=stages)
    return out
