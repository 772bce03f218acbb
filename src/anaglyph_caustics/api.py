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

import contextlib
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from ._atomic import atomic_folder
from ._jsonutil import jsonable
from .errors import InputError
from .parameters import DesignParameters

__all__ = [
    "design_lens",
    "simulate",
    "report",
    "sweep",
    "demo",
    "list_examples",
    "Stages",
    "DEMO_WIDTH",
    "DEMO_PHOTONS",
    "RUN_FILE",
]

#: Default image width of the demo, pixels (chosen so the whole demo fits in 2 minutes on
#: a 2-core machine; see ``benchmarks/bench_demo.py``).
DEMO_WIDTH = 200
#: Default photon count of the demo's simulation.
DEMO_PHOTONS = 60_000_000
#: Name of the file, in every lens folder, that records how it was made.
RUN_FILE = "run.json"
#: Relaxation history file in the lens folder.
HISTORY_FILE = "history.json"


def _version() -> str:
    from . import __version__

    return __version__


class Stages:
    """Times the stages of a run and reports them (the progress display of the CLI).

    Parameters
    ----------
    names : sequence of str, optional
        The stages expected, for a progress bar with a known total.
    echo : callable, optional
        Called with one line of text at the start of every stage (``None``: silent).
    bar : bool
        Show one tqdm bar on stderr over all stages.

    Attributes
    ----------
    times : dict
        Wall-clock seconds each finished stage took, in order.
    cpu_times : dict
        CPU seconds of this process (all threads) in each stage; on a busy machine this is
        a steadier figure than the wall clock.
    """

    def __init__(self, names=(), *, echo=None, bar=False):
        self.names = list(names)
        self.echo = echo
        self.times: dict[str, float] = {}
        self.cpu_times: dict[str, float] = {}
        self._bar = None
        if bar:
            from tqdm import tqdm

            self._bar = tqdm(total=len(self.names) or None, file=sys.stderr, unit="stage",
                             leave=False,
                             bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}]")

    @contextlib.contextmanager
    def stage(self, name: str):
        """Context manager timing one stage called ``name``."""
        if self._bar is not None:
            self._bar.set_description_str(name)
        elif self.echo is not None:
            self.echo(f"{name} ...")
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0
            self.cpu_times[name] = self.cpu_times.get(name, 0.0) + time.process_time() - c0
            if self._bar is not None:
                self._bar.update(1)

    def close(self):
        """Close the progress bar, if any."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _stages(stages):
    return stages if stages is not None else Stages()


def list_examples() -> dict:
    """Return the built-in examples: name → one-line description."""
    from . import examples

    return dict(examples.EXAMPLES)


def _check_file(path, what):
    p = Path(path)
    if not p.exists():
        raise InputError(f"{what} file {p} does not exist; check the path")
    if not p.is_file():
        raise InputError(f"{what} path {p} is not a file; give an image file")
    return p


def _load_inputs(intensity, disparity, example, width, cue_kind=None):
    """Arrays and a description of where they came from."""
    if example is not None:
        if intensity is not None or disparity is not None:
            raise InputError(
                "give either an example or an intensity and a disparity file, not both")
        from . import examples

        if example not in examples.EXAMPLES:
            raise InputError(
                f"unknown example {example!r}; use one of {', '.join(examples.EXAMPLES)}"
            )
        if width is not None and (int(width) != width or width < 2):
            raise InputError(f"example width must be an integer of at least 2 pixels, got {width}")
        inten, cue, info = examples.load_example(example, width=width)
        source = {"example": example, "width": width, "info": _jsonable(info)}
        return np.asarray(inten, float), np.asarray(cue, float), source
    if intensity is None or disparity is None:
        raise InputError(
            "give an intensity and a disparity image (or --example NAME); see --help"
        )
    if width is not None:
        raise InputError("--width only applies to built-in examples; resize your images instead")
    from . import inputs

    pi = _check_file(intensity, "intensity")
    pd = _check_file(disparity, "disparity")
    inten = np.asarray(inputs.load_intensity(pi), float)
    # the cue kind decides how invalid pixels are filled (the farther neighbour wins)
    cue = np.asarray(inputs.load_cue(pd, cue_kind=cue_kind or "disparity"), float)
    if inten.shape != cue.shape:
        raise InputError(
            f"intensity image is {inten.shape[1]}×{inten.shape[0]} px but the disparity image is "
            f"{cue.shape[1]}×{cue.shape[0]} px; give images of the same size"
        )
    source = {"intensity_file": str(pi.absolute()), "disparity_file": str(pd.absolute())}
    return inten, cue, source


def _jsonable(obj):
    """JSON-ready values for run records (arrays above 64 elements summarised by shape)."""
    return jsonable(obj, max_array_size=64)


def _param_dict(p):
    return None if p is None else _jsonable(p.to_dict() if hasattr(p, "to_dict") else p)


def _write_json(path, data):
    Path(path).write_text(json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def _save_input_images(folder: Path, intensity, cue):
    """Keep the arrays the design used, so the folder reproduces the run on its own."""
    d = folder / "inputs"
    d.mkdir()
    np.save(d / "intensity.npy", np.asarray(intensity, dtype=np.float32))
    np.save(d / "cue.npy", np.asarray(cue, dtype=np.float32))


def _example_params(params, inten, example_pixel_size):
    """For an example, make the caustic as wide as the screen distance (paper §6.1).

    Applies only when the pixel size was left at its default (``example_pixel_size``).
    """
    from .parameters import Setup

    s = params.setup
    if not example_pixel_size or s.pixel_size != Setup().pixel_size:
        return params
    pixel = s.screen_distance / inten.shape[1]
    return params.replace(setup=Setup(s.screen_distance, pixel, s.row_height))


def _write_lens(folder, intensity, disparity, example, width, params, cue_kind, geometry,
                fabrication, formats, stages, command, example_pixel_size=True,
                postprocess=None):
    """Design a lens and write its files into the existing (temporary) ``folder``."""
    folder = Path(folder)
    params = params if params is not None else DesignParameters()
    with stages.stage("read inputs"):
        inten, cue, source = _load_inputs(intensity, disparity, example, width, cue_kind)
        if example is not None and cue_kind is None:
            cue_kind = (source.get("info") or {}).get("cue_kind", "disparity")
        cue_kind = cue_kind or "disparity"
        if example is not None:
            params = _example_params(params, inten, example_pixel_size)
        _save_input_images(folder, inten, cue)
    with stages.stage("design"):
        from . import design as design_mod

        des = design_mod.design(inten, cue, params, cue_kind=cue_kind)
    pp_report = None
    if postprocess is not None:
        with stages.stage("post-processing"):
            from . import postprocess as pp_mod

            des, pp_report = pp_mod.postprocess(des, postprocess)
    with stages.stage("geometry"):
        from . import geometry as geometry_mod

        gparams = geometry if geometry is not None else geometry_mod.GeometryParameters()
        geom = geometry_mod.build_geometry(des, gparams)
    with stages.stage("fabrication files"):
        from .exchange import write_fabrication_files

        fab = write_fabrication_files(geom, folder, params=fabrication, formats=formats)
    with stages.stage("lens.json and preview"):
        from .exchange import lens_json, preview

        extra = {
            "fabrication": _jsonable(fab),
            "fabrication_parameters": _param_dict(fabrication),
            "source": source,
            "cue_kind": cue_kind,
        }
        if pp_report is not None:
            extra["postprocess"] = _jsonable(pp_report)
        lens_json.write_lens_json(folder / "lens.json", des, geom, extra=extra)
        preview.write_preview(des, folder / "preview.png")
        lens_json.write_history(des, folder / HISTORY_FILE)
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
                "fabrication": _param_dict(fabrication),
                "formats": list(formats) if formats is not None else None,
            },
            "fabrication": _jsonable(fab),
            "stage_seconds": dict(stages.times),
        }
        _write_json(folder / RUN_FILE, run)
    return des, geom, fab


def design_lens(intensity=None, disparity=None, *, example=None, width=None, out,
                params=None, cue_kind=None, geometry=None, fabrication=None, formats=None,
                overwrite=False, progress=False, stages=None, command=None,
                example_pixel_size=True, postprocess=None) -> Path:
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
        Fabrication files to write (default: all).
    overwrite : bool
        Replace an existing folder (only once the new one is complete).
    progress : bool
        Print stage lines on stderr.
    stages : Stages, optional
        Collects the time of each stage (the CLI passes its progress display).
    command : sequence of str, optional
        The command line to record in ``run.json``.
    example_pixel_size : bool
        For an example whose pixel size was left at the default (1 mm), use
        ``screen_distance / width`` instead, so the caustic is as wide as the screen
        distance (the paper's rule of thumb, §6.1).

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
    """
    if stages is None:
        stages = Stages(echo=(lambda s: print(s, file=sys.stderr)) if progress else None)
    out = Path(out)
    with atomic_folder(out, overwrite=overwrite) as tmp:
        _write_lens(tmp, intensity, disparity, example, width, params, cue_kind, geometry,
                    fabrication, formats, stages, command, example_pixel_size, postprocess)
    return out


def _simulate_fn():
    """``simulation.simulate`` (falls back to ``simulation.run.simulate``)."""
    from . import simulation

    fn = getattr(simulation, "simulate", None)
    if fn is None:
        from .simulation import run

        fn = run.simulate
    return fn


def _check_lens_dir(lens_dir) -> Path:
    p = Path(lens_dir)
    if not p.is_dir():
        raise InputError(f"lens folder {p} does not exist; run anaglyph-caustics design first")
    if not (p / "lens.json").is_file():
        raise InputError(
            f"{p} holds no lens.json; give a folder written by anaglyph-caustics design"
        )
    return p


def simulate(lens_dir, params=None, *, progress=False, stages=None, compare=False) -> dict:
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
    compare : bool
        Also trace the lens's other outline (as designed / as fabricated) into a second
        folder (see :func:`anaglyph_caustics.simulation.run.simulate`).

    Returns
    -------
    dict
        The metrics also written to ``lens_dir/simulation/metrics.json``.
    """
    p = _check_lens_dir(lens_dir)
    stages = _stages(stages)
    with stages.stage("simulation"):
        if compare:
            return _simulate_fn()(p, params, progress=progress, compare=True)
        return _simulate_fn()(p, params, progress=progress)


def report(lens_dir, *, stages=None) -> Path:
    """Write ``report.html`` into a lens folder (the ``report`` command); returns its path."""
    from .report import write_report

    p = _check_lens_dir(lens_dir)
    stages = _stages(stages)
    with stages.stage("report"):
        return write_report(p)


def sweep(lens_dir=None, *, intensity=None, disparity=None, example=None, width=None,
          params=None, cue_kind=None, out=None, overall_intensities=None,
          error_balances=None, overwrite=False, stages=None):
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

    Returns
    -------
    Path
        The sweep folder with ``sweep.png``, ``sweep_errors.png`` and ``sweep.json``.
    """
    from .report.sweep import run_sweep

    return run_sweep(lens_dir, intensity=intensity, disparity=disparity, example=example,
                     width=width, params=params, cue_kind=cue_kind, out=out,
                     overall_intensities=overall_intensities, error_balances=error_balances,
                     overwrite=overwrite, stages=stages)


def demo(out="anaglyph-demo", *, example="motorcycle", intensity=None, disparity=None,
         width=None, params=None, cue_kind=None, geometry=None, fabrication=None,
         formats=None, simulation=None, overwrite=False, progress=False, stages=None,
         command=None, example_pixel_size=True, postprocess=None) -> Path:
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
        Tracer parameters (default: :data:`DEMO_PHOTONS` photons).
    params : DesignParameters, optional
        Design parameters (default: the defaults with ``intensity_encoding="srgb"``, since
        the demo's pictures are photographs).
    **other
        ``params``, ``cue_kind``, ``geometry``, ``fabrication``, ``postprocess``, ``formats``,
        ``overwrite``, ``progress``, ``stages``, ``command``, ``example_pixel_size``: as
        for :func:`design_lens`.

    Returns
    -------
    Path
        The folder; open ``report.html`` in it first.
    """
    from . import simulation as sim_mod
    from .report import write_report

    if intensity is not None or disparity is not None:
        example = None
    elif width is None:
        width = DEMO_WIDTH
    if simulation is None:
        simulation = sim_mod.SimulationParameters(photons=DEMO_PHOTONS)
    if params is None:  # the demo's pictures are photographs: design for their linear light
        params = DesignParameters(intensity_encoding="srgb")
    if stages is None:
        stages = Stages(echo=(lambda s: print(s, file=sys.stderr)) if progress else None)
    out = Path(out)
    with atomic_folder(out, overwrite=overwrite) as tmp:
        _write_lens(tmp, intensity, disparity, example, width, params, cue_kind, geometry,
                    fabrication, formats, stages, command, example_pixel_size, postprocess)
        with stages.stage("simulation"):
            _simulate_fn()(tmp, simulation, progress=False)
        with stages.stage("report"):
            write_report(tmp)
    return out
