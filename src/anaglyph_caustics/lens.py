"""The lens a user holds: its design, its geometry, and what can be done with them.

:class:`Lens` is to this package what ``trimesh.Trimesh`` is to trimesh: one object with
the per-pixel design (:class:`~anaglyph_caustics.design_types.LensDesign`) and the row
outlines (:class:`~anaglyph_caustics.geometry_types.LensGeometry`), derived data as
cached properties (the watertight solid, the flat arrays of the tracer), and the steps
that follow the design as methods: :meth:`Lens.save`, :meth:`Lens.export`,
:meth:`Lens.simulate`, :meth:`Lens.report`. :meth:`Lens.load` opens a lens folder
through the one reader, :func:`anaglyph_caustics.exchange.lens_folder.read_lens_folder`.

The command line's ``simulate``, ``report`` and ``refine`` and the folder-level functions
of :mod:`anaglyph_caustics.api` are thin wrappers around this class.

Examples
--------
>>> from anaglyph_caustics import Lens
>>> from anaglyph_caustics.examples import load_example
>>> inten, cue, info = load_example("circle", width=8)
>>> lens = Lens.from_arrays(inten, cue, cue_kind=info["cue_kind"])
>>> lens.shape
(8, 8)
>>> len(lens.geometry.rows)
8
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from .design_types import LensDesign
from .errors import InputError
from .exchange.lens_folder import LensFolder, read_lens_folder
from .geometry_types import LensGeometry

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from numpy.typing import ArrayLike

    from .exchange.layout import FabricationParameters
    from .geometry import GeometryParameters
    from .parameters import DesignParameters
    from .process import FabricationProcess
    from .record_types import SimulationMetrics
    from .simulation.parameters import SimulationParameters
    from .stages import Stages

__all__ = ["Lens", "EXPORT_FORMATS"]

#: File suffix → (format of :func:`~anaglyph_caustics.exchange.write_fabrication_files`,
#: the file it writes). The suffix picks what :meth:`Lens.export` writes.
EXPORT_FORMATS = {
    ".stl": ("stl", "lens.stl"),
    ".3mf": ("3mf", "lens.3mf"),
    ".ply": ("ply", "lens.ply"),
    ".obj": ("obj", "lens.obj"),
    ".svg": ("svg", "rows.svg"),
    ".dxf": ("dxf", "rows.dxf"),
}


class Lens:
    """A designed lens: the design, its row outlines and the records of how it was made.

    Parameters
    ----------
    design : LensDesign
        The per-pixel design: targets, prisms, errors; arrays of shape ``(H, W)``, SI
        units (metres, radians).
    geometry : LensGeometry
        The row outlines as designed, metres (screen plane z = 0).
    as_fabricated : LensGeometry, optional
        The outlines the fabrication process leaves (rounded corners, fillets); the
        simulation traces them when present.
    records : dict, optional
        How the lens was made, as ``lens.json`` keeps it (``fabrication``, ``source``,
        ``cue_kind``, ``process``, ...: the
        :data:`~anaglyph_caustics.exchange.lens_folder.RECORD_KEYS`).
    folder : str or Path, optional
        The lens folder the lens was read from or saved to; :meth:`simulate` and
        :meth:`report` write into it.

    Attributes
    ----------
    design, geometry, as_fabricated, records, folder
        As given (``folder`` as a :class:`~pathlib.Path` or ``None``).

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from anaglyph_caustics import Lens
    >>> from anaglyph_caustics.simulation import SimulationParameters
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     folder = Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6))).save(
    ...         Path(tmp) / "lens", formats=())
    ...     m = Lens.load(folder).simulate(SimulationParameters(photons=20_000, seed=1))
    >>> 0 < m["light_throughput"] <= 1
    True
    """

    def __init__(self, design: LensDesign, geometry: LensGeometry, *,
                 as_fabricated: LensGeometry | None = None, records: dict | None = None,
                 folder: str | os.PathLike | None = None) -> None:
        if not isinstance(design, LensDesign):
            raise InputError(f"design must be a LensDesign, got {type(design).__name__}")
        if not isinstance(geometry, LensGeometry):
            raise InputError(f"geometry must be a LensGeometry, got {type(geometry).__name__}")
        if as_fabricated is not None and not isinstance(as_fabricated, LensGeometry):
            raise InputError("as_fabricated must be a LensGeometry or None")
        self.design = design
        self.geometry = geometry
        self.as_fabricated = as_fabricated
        self.records = dict(records or {})
        self.folder = None if folder is None else Path(folder)
        self._document: dict | None = None

    def __repr__(self) -> str:
        h, w = self.shape
        where = f", folder={str(self.folder)!r}" if self.folder is not None else ""
        return (f"<Lens {w}×{h} px, {len(self.geometry.rows)} rows, "
                f"{self.design.params._material.name}{where}>")

    # ----------------------------------------------------------------------------------
    # making and reading

    @classmethod
    def from_arrays(cls, intensity: ArrayLike, cue: ArrayLike,
                    params: DesignParameters | None = None, *, cue_kind: str = "disparity",
                    geometry: GeometryParameters | None = None) -> Lens:
        """Design a lens from an intensity image and a depth cue, in memory.

        Parameters
        ----------
        intensity : ndarray of shape (H, W)
            Target intensity in [0, 1].
        cue : ndarray of shape (H, W)
            Disparity, depth or parallax, any unit (mapped onto metres by
            :func:`anaglyph_caustics.targets.physical_targets`).
        params : DesignParameters, optional
            Setup, material, relaxation (default :class:`DesignParameters`).
        cue_kind : {"disparity", "depth", "parallax"}
            What ``cue`` holds.
        geometry : GeometryParameters, optional
            Row-profile settings (default :class:`GeometryParameters`).

        Returns
        -------
        Lens
            Without a folder: :meth:`save` it to simulate or report it.

        Examples
        --------
        >>> import numpy as np
        >>> lens = Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6)))
        >>> lens.shape, lens.folder is None
        ((2, 6), True)
        """
        from . import design as design_mod
        from . import geometry as geometry_mod
        from .parameters import DesignParameters

        des = design_mod.design(intensity, cue,
                                params if params is not None else DesignParameters(),
                                cue_kind=cue_kind)
        geo = geometry_mod.build_geometry(
            des, geometry if geometry is not None else geometry_mod.GeometryParameters())
        return cls(des, geo, records={"cue_kind": cue_kind})

    @classmethod
    def load(cls, folder: str | os.PathLike) -> Lens:
        """Read a lens folder (``lens.json`` and its sidecar ``lens.npz``).

        Parameters
        ----------
        folder : str or Path
            A folder written by ``anaglyph-caustics design`` or :meth:`save`.

        Returns
        -------
        Lens
            With ``folder`` set, so that :meth:`simulate` and :meth:`report` write there.

        Raises
        ------
        InputError
            No such folder, no ``lens.json``, a broken one, or one without geometry.

        Examples
        --------
        >>> import tempfile, numpy as np
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     folder = Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6))).save(
        ...         Path(tmp) / "lens", formats=())
        ...     Lens.load(folder).design.params.setup.screen_distance
        0.2
        """
        return cls._from_folder(read_lens_folder(folder))

    @classmethod
    def _from_folder(cls, f: LensFolder) -> Lens:
        if f.geometry is None:
            raise InputError(f"{f.path} holds no lens geometry; run anaglyph-caustics design again")
        lens = cls(f.design, f.geometry, as_fabricated=f.as_fabricated, records=f.records,
                   folder=f.path)
        lens._document = f.document
        return lens

    def _as_folder(self) -> LensFolder:
        """Return the lens as the simulation and the report read a folder (no second read)."""
        if self.folder is None:
            raise InputError("this lens has no folder yet; save it first: lens.save(folder)")
        if self._document is None:  # saved by this object: the document is on disk
            f = read_lens_folder(self.folder)
            self._document = f.document
            return f
        return LensFolder(path=self.folder, design=self.design, geometry=self.geometry,
                          as_fabricated=self.as_fabricated, document=self._document)

    def _reread_records(self) -> None:
        """Take the record entries of the folder's ``lens.json`` anew.

        For a lens loaded before its ``lens.json`` recorded the fabrication files (the
        demo traces it while they are written): the design and the geometry are the
        same, so only the :data:`~.exchange.lens_folder.RECORD_KEYS` entries are read;
        where one of them keeps an array in the sidecar the whole folder is read again.
        """
        import json

        from .exchange.lens_folder import LENS_FILE, RECORD_KEYS
        from .exchange.lens_json import _REF

        if self.folder is None or self._document is None:
            return
        try:
            d = json.loads((self.folder / LENS_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"{self.folder / LENS_FILE} cannot be read again: {exc}") from exc
        records = {k: d[k] for k in RECORD_KEYS if k in d}
        old = self._document
        if f'"{_REF}"' in json.dumps(records) or not set(d) - set(records) <= set(old):
            f = read_lens_folder(self.folder)
            self._document, self.records = f.document, f.records
            return
        # the document as read from the folder: its order, the sidecar's arrays kept
        self._document = {k: records[k] if k in records else old[k] for k in d}
        self.records = records

    # ----------------------------------------------------------------------------------
    # derived data

    @property
    def shape(self) -> tuple[int, int]:
        """The image shape ``(H, W)``: rows of prisms and prisms per row."""
        h, w = self.design.shape
        return int(h), int(w)

    @property
    def params(self):
        """The :class:`~anaglyph_caustics.parameters.DesignParameters` of the design."""
        return self.design.params

    @functools.cached_property
    def solid(self):
        """The whole lens as one watertight triangle mesh (``trimesh.Trimesh``), metres.

        Vertices (V, 3) ``(x, y, z)``, faces (F, 3) with outward normals
        (:func:`anaglyph_caustics.exchange.mesh.lens_solid`, checked). Built once.

        Examples
        --------
        >>> import numpy as np
        >>> lens = Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6)))
        >>> lens.solid.is_watertight
        True
        """
        from .exchange.mesh import lens_solid

        return lens_solid(self.geometry).to_trimesh()

    @functools.cached_property
    def flat_arrays(self) -> tuple:
        """The outlines concatenated for the numba kernels (built once).

        Returns
        -------
        tuple
            ``(vertices (M, 2) metres, kind (M,) int8, pixel (M,) int32, start (R + 1,)
            int64, row_index (R,) int32, y_range (R, 2) metres)``; see
            :meth:`LensGeometry.flat_arrays`.
        """
        return self.geometry.flat_arrays()

    # ----------------------------------------------------------------------------------
    # writing

    def save(self, folder: str | os.PathLike, *, overwrite: bool = False,
             formats: Sequence[str] | None = None,
             fabrication: FabricationParameters | None = None,
             process: FabricationProcess | None = None) -> Path:
        """Write the lens as a lens folder that :meth:`load` reads back.

        The folder (written atomically) holds ``lens.json`` with its sidecar
        ``lens.npz``, ``preview.png``, ``history.json`` and the fabrication files. It has
        no ``run.json`` or ``inputs/`` (those record a design run): ``refine`` needs a
        folder written by ``design``.

        Parameters
        ----------
        folder : str or Path
            The folder to write.
        overwrite : bool
            Replace an existing folder written by this tool.
        formats : iterable of str, optional
            Fabrication files to write (subset of ``svg, dxf, stl, 3mf, ply, obj``;
            default svg, dxf, stl and 3mf, ``()`` none).
        fabrication : FabricationParameters, optional
            Sheet layout, kerf, holes (default: those recorded with the lens, else the
            defaults).
        process : FabricationProcess, optional
            The process that makes the lens (default: the recorded one, if any).

        Returns
        -------
        Path
            The folder; ``self.folder`` is set to it.

        Examples
        --------
        >>> import tempfile, numpy as np
        >>> from pathlib import Path
        >>> lens = Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6)))
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     path = lens.save(Path(tmp) / "lens", formats=("svg",))
        ...     sorted(p.name for p in path.iterdir())
        ...     Lens.load(path).shape
        ['history.json', 'lens.json', 'lens.npz', 'preview.png', 'rows.svg']
        (2, 6)
        """
        from ._atomic import atomic_folder
        from ._jsonutil import jsonable
        from .exchange import lens_json, preview, write_fabrication_files

        fabrication, process = self._fabrication(fabrication, process)
        out = Path(folder)
        with atomic_folder(out, overwrite=overwrite) as tmp:
            fab = write_fabrication_files(self.geometry, tmp, params=fabrication,
                                          formats=formats, process=process,
                                          density=self.design.params._material.density)
            extra = {**self.records, "fabrication": jsonable(fab, max_array_size=64),
                     "fabrication_parameters": None if fabrication is None
                     else fabrication.to_dict()}
            if process is not None:
                extra["process"] = process.to_dict()
            lens_json.write_lens_json(Path(tmp) / "lens.json", self.design, self.geometry,
                                      extra=extra, as_fabricated=self.as_fabricated)
            preview.write_preview(self.design, Path(tmp) / "preview.png")
            lens_json.write_history(self.design, Path(tmp) / "history.json")
        self.folder = out
        self._document = None
        self.records = extra
        return out

    def _fabrication(self, fabrication, process):
        """Return the fabrication parameters and process: as given, else as recorded."""
        if fabrication is None and self.records.get("fabrication_parameters"):
            from .exchange.layout import FabricationParameters

            fabrication = FabricationParameters(**{
                k: (tuple(v) if isinstance(v, list) else v)
                for k, v in self.records["fabrication_parameters"].items()})
        if process is None and self.records.get("process"):
            from .process import FabricationProcess

            process = FabricationProcess.from_dict(self.records["process"])
        return fabrication, process

    def export(self, path: str | os.PathLike, *,
               fabrication: FabricationParameters | None = None,
               process: FabricationProcess | None = None) -> Path:
        """Write one fabrication file; its suffix picks the format.

        ``.stl``, ``.3mf``, ``.ply``, ``.obj``: the watertight solid, millimetres;
        ``.svg``, ``.dxf``: the rows laid out on sheets as cut outlines, millimetres.
        The bytes are those that ``design`` writes into a lens folder for the same lens
        (:func:`anaglyph_caustics.exchange.write_fabrication_files`: kerf, coordinate
        grid, holes, labels).

        Parameters
        ----------
        path : str or Path
            The file to write (replaced atomically if it exists).
        fabrication : FabricationParameters, optional
            Sheet layout, kerf, holes (default: those recorded with the lens).
        process : FabricationProcess, optional
            The process (default: the recorded one, if any).

        Returns
        -------
        Path

        Raises
        ------
        InputError
            A suffix other than those above, or a folder that does not exist.

        Examples
        --------
        >>> import tempfile, numpy as np
        >>> from pathlib import Path
        >>> lens = Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6)))
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     stl = lens.export(Path(tmp) / "lens.stl")
        ...     stl.read_bytes()[:26]
        b'anaglyph-caustics lens sol'
        """
        return self.export_files([path], fabrication=fabrication, process=process)[0]

    def export_files(self, paths: Sequence[str | os.PathLike], *,
                     fabrication: FabricationParameters | None = None,
                     process: FabricationProcess | None = None) -> list[Path]:
        """Write several fabrication files at once; each one's suffix picks its format.

        The files of :meth:`export`, with the solid built once for all the mesh formats.
        Every path is checked before anything is written.

        Parameters
        ----------
        paths : sequence of str or Path
            The files to write (each replaced atomically if it exists); at most one per
            format.
        fabrication, process
            As for :meth:`export`.

        Returns
        -------
        list of Path
            ``paths``, in their order.

        Raises
        ------
        InputError
            A suffix other than those of :meth:`export`, two files of one format, or a
            folder that does not exist.
        """
        from ._atomic import atomic_file
        from .exchange import write_fabrication_files

        out = [Path(p) for p in paths]
        fmts = []
        for path in out:
            suffix = path.suffix.lower()
            if suffix not in EXPORT_FORMATS:
                raise InputError(f"cannot tell the format of {path.name}; give a file ending "
                                 f"in {', '.join(EXPORT_FORMATS)}")
            if not path.parent.is_dir():
                raise InputError(f"folder {path.parent} does not exist; create it first")
            fmts.append(EXPORT_FORMATS[suffix])
        dup = sorted({f for f, _ in fmts if [g for g, _ in fmts].count(f) > 1})
        if dup:
            raise InputError(f"more than one {'/'.join(dup)} file asked for; give one file "
                             "per format")
        if not out:
            return out
        fabrication, process = self._fabrication(fabrication, process)
        with tempfile.TemporaryDirectory(prefix=".anaglyph-caustics-export-",
                                         dir=out[0].parent) as tmp:
            write_fabrication_files(self.geometry, tmp, params=fabrication,
                                    formats=tuple(f for f, _ in fmts), process=process,
                                    density=self.design.params._material.density)
            for path, (_, name) in zip(out, fmts, strict=True):
                with atomic_file(path) as dst:
                    shutil.move(os.path.join(tmp, name), dst)
        return out

    # ----------------------------------------------------------------------------------
    # the steps that follow the design

    def simulate(self, params: SimulationParameters | None = None, *, progress: bool = False,
                 tilts: Sequence[float] | None = None, scheduler: object = None,
                 unit_photons: int | None = None, eta: Callable[[float], object] | None = None,
                 compare: bool = False, stages: Stages | None = None) -> SimulationMetrics:
        """Photon-trace the lens and write ``simulation/`` into its folder.

        Parameters
        ----------
        params : SimulationParameters, optional
            Photons, seed, sun, spectrum, screens, outline (default
            :class:`SimulationParameters` with the 9 default screens).
        progress : bool
            Show the tracer's progress bar.
        tilts : sequence of float, optional
            Also trace the lens under these tilts, radians, into ``tilt/`` (rotation
            parallax, §3.1).
        scheduler : str or distributed.Client, optional
            Trace on a Dask cluster, in units of ``unit_photons`` photons.
        unit_photons : int, optional
            Photons per unit of work on the cluster.
        eta : callable, optional
            Called with the estimated seconds of tracing left after the first batch.
        compare : bool
            Also trace the other outline (as designed / as fabricated) into a second
            folder.
        stages : Stages, optional
            Collects the stage times.

        Returns
        -------
        dict
            The metrics written to ``simulation/metrics.json`` (with ``"tilt"``, the
            summary of ``tilt/tilt.json``, when ``tilts`` are given), plus ``"files"``
            and ``"folder"``.

        Raises
        ------
        InputError
            A lens without a folder (:meth:`save` it first), a folder that cannot be
            written, or bad parameters.

        Examples
        --------
        >>> import tempfile, numpy as np
        >>> from pathlib import Path
        >>> from anaglyph_caustics.simulation import SimulationParameters
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     lens = Lens.load(Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6)))
        ...                      .save(Path(tmp) / "lens", formats=()))
        ...     m = lens.simulate(SimulationParameters(photons=20_000, seed=1))
        ...     (lens.folder / "simulation" / "metrics.json").is_file()
        True
        >>> m["photons"]["emitted"]
        20000
        """
        from .simulation import run as simulation_run
        from .stages import Stages

        lens = self._as_folder()
        stages = stages if stages is not None else Stages()
        kw: dict[str, Any] = ({} if scheduler is None
                              else {"scheduler": scheduler, "unit_photons": unit_photons})
        with stages.stage("simulation"):
            metrics = cast("SimulationMetrics", simulation_run.simulate(
                lens, params, progress=progress, eta=eta, compare=compare, **kw))
        if tilts is not None:
            from .simulation.tilt import simulate_tilts

            with stages.stage("tilt sequence"):
                metrics["tilt"] = simulate_tilts(lens, tilts, params)
        return metrics

    def report(self, *, stages: Stages | None = None) -> Path:
        """Write ``report.html`` into the lens folder (works before a simulation too).

        Parameters
        ----------
        stages : Stages, optional
            Collects the stage time.

        Returns
        -------
        Path
            ``folder/report.html``: one self-contained page (inline CSS and images).

        Raises
        ------
        InputError
            A lens without a folder (:meth:`save` it first), or a folder that cannot be
            written.

        Examples
        --------
        >>> import tempfile, numpy as np
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     lens = Lens.load(Lens.from_arrays(np.full((2, 6), 0.5), np.zeros((2, 6)))
        ...                      .save(Path(tmp) / "lens", formats=()))
        ...     lens.report().name
        'report.html'
        """
        from ._atomic import check_writable
        from .report import write_report
        from .stages import Stages

        lens = self._as_folder()
        check_writable(lens.path)  # before the figures are made
        stages = stages if stages is not None else Stages()
        with stages.stage("report"):
            return write_report(lens)
