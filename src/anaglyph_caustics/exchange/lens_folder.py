"""The one reader of a lens folder: ``lens.json`` (+ ``lens.npz``), ``run.json``, metrics.

A lens folder is what ``anaglyph-caustics design`` writes (``docs/lens-json.md``). Every
command that opens one (``simulate``, ``report``, ``refine``, ``sweep``, the tilt
sequence) reads it through :func:`read_lens_folder`, so that the checks and the error
messages are the same everywhere:

* :func:`check_lens_folder` -- the folder exists and holds a ``lens.json``;
* :func:`read_lens_folder` -- the design, the geometry and the as-fabricated outline,
  rebuilt from ``lens.json`` and its sidecar, as a :class:`LensFolder`;
* :func:`read_run_record` -- ``run.json``, the parameters the folder was made with;
* :func:`read_simulation_metrics` -- ``simulation/metrics.json``, if the lens was traced.

Every failure is an :class:`~anaglyph_caustics.errors.InputError` that names the file and
says what to do.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ..design_types import LensDesign
from ..errors import InputError
from ..geometry_types import LensGeometry

__all__ = [
    "LENS_FILE",
    "RUN_FILE",
    "METRICS_FILE",
    "RECORD_KEYS",
    "LensFolder",
    "check_lens_folder",
    "read_lens_folder",
    "as_lens_folder",
    "read_run_record",
    "read_simulation_metrics",
]

#: The lens document of a lens folder (its arrays in the sidecar ``lens.npz``).
LENS_FILE = "lens.json"
#: The record of how a lens folder was made (parameters, command, version).
RUN_FILE = "run.json"
#: The simulation's metrics, relative to the lens folder.
METRICS_FILE = "simulation/metrics.json"
#: Top-level entries of ``lens.json`` that the design step adds to the lens document:
#: the records of how the lens was made, kept when a lens is saved again.
RECORD_KEYS = ("fabrication", "fabrication_parameters", "source", "cue_kind", "postprocess",
               "process", "constrained_design", "refinement")


@dataclass(frozen=True)
class LensFolder:
    """What a lens folder holds, as read by :func:`read_lens_folder`.

    Attributes
    ----------
    path : Path
        The folder.
    design : LensDesign
        Per-pixel arrays ``(H, W)`` and the design parameters (SI units).
    geometry : LensGeometry or None
        The row outlines as designed, metres (``None``: read without geometry).
    as_fabricated : LensGeometry or None
        The outlines the fabrication process leaves (``None``: an ideal lens, or read
        without geometry).
    document : dict
        ``lens.json`` with the sidecar's arrays put back
        (:func:`~anaglyph_caustics.exchange.lens_json.read_lens_json`).
    """

    path: Path
    design: LensDesign
    geometry: LensGeometry | None = None
    as_fabricated: LensGeometry | None = None
    document: dict = field(default_factory=dict, repr=False)

    @property
    def records(self) -> dict:
        """The document's :data:`RECORD_KEYS` entries (fabrication, source, cue kind, ...)."""
        return {k: self.document[k] for k in RECORD_KEYS if k in self.document}


def check_lens_folder(path) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` if it is a folder with a ``lens.json``.

    Raises
    ------
    InputError
        No such folder, or no ``lens.json`` in it.

    Examples
    --------
    >>> check_lens_folder("no-such-folder")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    anaglyph_caustics.errors.InputError: lens folder no-such-folder does not exist; ...
    """
    p = Path(path)
    if not p.is_dir():
        raise InputError(f"lens folder {p} does not exist; run anaglyph-caustics design first")
    if not (p / LENS_FILE).is_file():
        raise InputError(
            f"{p} holds no lens.json; give a folder written by anaglyph-caustics design"
        )
    return p


def _wrap(p: Path, what: str, fn, *args):
    """Call ``fn(*args)``; turn any failure but an InputError into one naming ``p``."""
    try:
        return fn(*args)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(
            f"{p} {what} ({type(exc).__name__}: {exc}); design the lens again"
        ) from exc


def read_lens_folder(path, *, geometry: str = "required") -> LensFolder:
    """Read a lens folder: the design, the geometry and the as-fabricated outline.

    Parameters
    ----------
    path : str or Path
        A folder written by ``anaglyph-caustics design``.
    geometry : {"required", "if-present", "skip"}
        ``"required"`` (to trace or export the lens): a ``lens.json`` without a geometry
        section is an error; ``"if-present"``: read it when there is one; ``"skip"``:
        read the design only (the sweep re-relaxes the design alone).

    Returns
    -------
    LensFolder

    Raises
    ------
    InputError
        Missing folder or ``lens.json``, unreadable JSON or sidecar, a broken design, or
        no geometry where one is required.
    """
    if geometry not in ("required", "if-present", "skip"):
        raise InputError(f"geometry must be 'required', 'if-present' or 'skip', not {geometry!r}")
    from ..geometry import geometry_from_dict
    from .lens_json import as_fabricated_from_dict, design_from_dict, read_lens_json

    p = check_lens_folder(path)
    f = p / LENS_FILE
    d = _wrap(f, "cannot be read", read_lens_json, f)
    design = _wrap(f, "is broken", design_from_dict, d)
    geo = fab = None
    gd = d.get("geometry")
    if geometry == "required" and not gd:
        raise InputError(f"{f} has no geometry section; design the lens again with geometry")
    if geometry != "skip" and gd:
        geo = _wrap(f, "is broken", geometry_from_dict, gd)
        fab = _wrap(f, "has a broken as-fabricated outline", as_fabricated_from_dict, d)
    return LensFolder(path=p, design=design, geometry=geo, as_fabricated=fab, document=d)


def as_lens_folder(lens) -> LensFolder:
    """Return ``lens`` if it is a :class:`LensFolder`, else read the folder it names.

    Parameters
    ----------
    lens : LensFolder, str or Path
        What was read already, or a folder to read (:func:`read_lens_folder`, geometry
        required).
    """
    return lens if isinstance(lens, LensFolder) else read_lens_folder(lens)


def _read_json(f: Path, fix: str) -> dict:
    try:
        d = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{f} cannot be read ({exc}); {fix}") from exc
    if not isinstance(d, dict):
        raise InputError(f"{f} is not a JSON object; {fix}")
    return d


def read_run_record(path, *, required: bool = False) -> dict:
    """Return ``run.json`` of a lens folder (``{}`` if it has none and it is not required).

    Raises
    ------
    InputError
        A ``run.json`` that cannot be read, or none where ``required``.
    """
    f = Path(path) / RUN_FILE
    if not f.is_file():
        if required:
            raise InputError(f"{f} is missing; design the lens again with this version")
        return {}
    return _read_json(f, "design the lens again with this version")


def read_simulation_metrics(path) -> dict | None:
    """Return ``simulation/metrics.json`` of a lens folder, or ``None`` before a simulation.

    Raises
    ------
    InputError
        A ``metrics.json`` that cannot be read.
    """
    f = Path(path) / METRICS_FILE
    if not f.is_file():
        return None
    return _read_json(f, "simulate the lens again")
