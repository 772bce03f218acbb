"""Write the fabrication files of a lens: the one dispatcher over the pure exporters.

:func:`write_fabrication_files` writes ``rows.svg`` (and ``rows-sheetNN.svg`` per sheet
when there is more than one), ``rows.dxf``, ``lens.stl``, ``lens.3mf``, ``lens.ply`` and
``lens.obj`` into a folder the caller owns (the caller makes the folder atomic). See
``docs/fabrication-files.md`` for what each file holds and how to use it.

Order of work: the sheet layout (bad parameters raise before anything is written), the
solid and its check (a broken solid raises before anything is written), then the solid's
four files in two worker threads (numba kernels and deflate run without the GIL; every
file is written piece by piece, never joined in memory) while this thread writes the SVG
and DXF. The files and their bytes do not depend on which thread finishes first.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ..errors import InputError
from ..geometry_types import LensGeometry
from .layout import FORMATS, FabricationParameters, layout_rows

__all__ = ["FabricationParameters", "FORMATS", "write_fabrication_files"]

#: Density of PMMA, kg/m³ (the default lens material).
PMMA_DENSITY = 1180.0
#: Worker threads for the solid's writers (2: this project's reference machine).
_WORKERS = 2
_ORDER = ("rows.svg", "rows-sheet", "rows.dxf", "lens.stl", "lens.3mf", "lens.ply", "lens.obj")


def _file_order(name):
    """Sort key: SVG (all sheets, then per sheet), DXF, STL, 3MF, PLY, OBJ."""
    for k, prefix in enumerate(_ORDER):
        if name.startswith(prefix):
            return (k, name)
    return (len(_ORDER), name)


def write_fabrication_files(geometry: LensGeometry, folder, params=None, formats=None, *,
                            density: float = PMMA_DENSITY, timings: bool = False) -> dict:
    """Write the chosen fabrication files into ``folder``.

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines (metres).
    folder : str or Path
        Existing folder to write into.
    params : FabricationParameters, optional
        Layout, kerf, holes, labels; default :class:`FabricationParameters`.
    formats : iterable of str, optional
        Subset of :data:`FORMATS`; default ``params.formats`` (all). ``()`` writes none.
    density : float
        Material density for the reported mass, kg/m³ (default PMMA, 1180).
    timings : bool
        Add ``seconds`` (wall time of every step) to the result; off by default so that
        the result, which goes into ``lens.json``, is the same on every run.

    Returns
    -------
    dict
        JSON-ready: ``files`` (name → size in bytes), ``triangles``, ``vertices``,
        ``volume_m3``, ``mass_kg``, ``density_kg_m3``, ``bounds_m`` ([[x, y, z] min,
        [x, y, z] max]), ``sheets`` (None when no SVG/DXF was asked for), ``notes``,
        ``formats``, and ``seconds`` (time per step) when ``timings`` is True.

    Raises
    ------
    InputError
        Bad parameters or formats, a row larger than the sheet, holes that do not fit.
    GeometryError
        The solid failed its checks; nothing of the solid is written.
    """
    p = params if params is not None else FabricationParameters()
    if not isinstance(p, FabricationParameters):
        raise InputError("params must be a FabricationParameters")
    if formats is None:
        fm = p.formats
    else:
        if isinstance(formats, str):
            formats = [formats]
        fm = FabricationParameters(formats=tuple(formats)).formats
    if not (isinstance(density, (int, float)) and math.isfinite(density) and density > 0):
        raise InputError(f"density must be a positive number of kg/m³, got {density!r}")
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"fabrication folder {folder} does not exist; create it first")
    files, seconds, notes = {}, {}, []
    out = {"files": files, "seconds": seconds, "notes": notes, "formats": list(fm)}

    def _write(name, data):
        (folder / name).write_bytes(data)
        return len(data)

    # the layout (bad parameters) and the solid (a broken solid) first: either error
    # stops everything before any file is written
    layout = None
    if "svg" in fm or "dxf" in fm:
        t = time.perf_counter()
        layout = layout_rows(geometry, p)
        seconds["layout"] = time.perf_counter() - t
        out["sheets"] = layout.n_sheets
        notes.extend(layout.notes)
    t = time.perf_counter()
    from .mesh import check_solid, expected_volume, lens_solid

    mesh = lens_solid(geometry, check=False)
    volume = check_solid(mesh, expected_volume(geometry))
    seconds["solid"] = time.perf_counter() - t
    mesh_formats = [f for f in fm if f in ("stl", "3mf", "ply", "obj")]
    sizes = {}
    # the mesh writers (numba and deflate, without the GIL) run in worker threads while
    # this thread lays out and writes the SVG/DXF (Python, with the GIL)
    with ThreadPoolExecutor(max_workers=_WORKERS) as pool:
        jobs = []
        if mesh_formats:
            from .mesh_io import MESH_PARTS

            def _mesh_job(f):
                # the file's pieces are written one after the other, never joined: a
                # 200 MB copy less per file
                t0 = time.perf_counter()
                name, parts = MESH_PARTS[f]
                n = 0
                with open(folder / name, "wb") as fh:
                    for piece in parts(mesh):
                        n += fh.write(piece)
                return f, name, n, time.perf_counter() - t0

            # the longest first, so that the two threads finish close together
            cost = {"3mf": 0, "obj": 1, "stl": 2, "ply": 3}
            jobs = [pool.submit(_mesh_job, f) for f in sorted(mesh_formats, key=cost.get)]
        try:
            if layout is not None:
                if "svg" in fm:
                    from .svg import svg_from_layout

                    t = time.perf_counter()
                    sizes["rows.svg"] = _write("rows.svg", svg_from_layout(layout).encode())
                    if layout.n_sheets > 1:
                        for s in range(layout.n_sheets):
                            name = f"rows-sheet{s + 1:02d}.svg"
                            sizes[name] = _write(name, svg_from_layout(layout, sheet=s).encode())
                    seconds["svg"] = time.perf_counter() - t
                if "dxf" in fm:
                    from .dxf import dxf_from_layout

                    t = time.perf_counter()
                    sizes["rows.dxf"] = _write("rows.dxf", dxf_from_layout(layout).encode())
                    seconds["dxf"] = time.perf_counter() - t
        finally:
            done = [j.result() for j in jobs]  # re-raises a writer's error
    for f, name, n, sec in done:
        sizes[name] = n
        seconds[f] = sec
    # a fixed order of the files, whichever writer finished first
    for name in sorted(sizes, key=_file_order):
        files[name] = sizes[name]
    v = mesh.vertices
    out.update(
        triangles=int(len(mesh.faces)),
        vertices=int(len(v)),
        volume_m3=float(volume),
        mass_kg=float(volume * density),
        density_kg_m3=float(density),
        bounds_m=[v.min(axis=0).tolist(), v.max(axis=0).tolist()],
    )
    out.setdefault("sheets", None)
    if not timings:
        del out["seconds"]
    return out
