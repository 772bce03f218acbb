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

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..errors import GeometryError, InputError
from ..geometry_types import LensGeometry
from .grid import float32_degenerate, grid_decimals
from .layout import DEFAULT_FORMATS, FORMATS, FabricationParameters, layout_rows

__all__ = ["FabricationParameters", "DEFAULT_FORMATS", "FORMATS", "write_fabrication_files",
           "cutting_time", "bill_of_material"]

#: Density of PMMA, kg/m³ (the default lens material).
PMMA_DENSITY = 1180.0
#: Worker threads for the solid's writers (2: this project's reference machine).
_WORKERS = 2
_ORDER = ("rows.svg", "rows-sheet", "rows.dxf", "lens.stl", "lens.3mf", "lens.ply", "lens.obj",
          "lens-part")


def _file_order(name):
    """Sort key: SVG (all sheets, then per sheet), DXF, STL, 3MF, PLY, OBJ."""
    for k, prefix in enumerate(_ORDER):
        if name.startswith(prefix):
            return (k, name)
    return (len(_ORDER), name)


def write_fabrication_files(geometry: LensGeometry, folder, params=None, formats=None, *,
                            process=None, density: float = PMMA_DENSITY,
                            timings: bool = False) -> dict:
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
        Subset of :data:`FORMATS`; default ``params.formats`` (svg, dxf, stl and 3mf).
        ``()`` writes none.
    process : FabricationProcess, optional
        The process that makes the lens. Its kerf compensates the cut paths unless
        ``params.kerf_mm`` is given; every written coordinate lies on the grid of its
        segment tolerance (without a process: 1 µm, the largest tolerance); its cutting
        speed gives the cutting time, its sheet thickness and bed the bill of material.
    density : float
        Density of the lens material, kg/m³, for the mass: pass the design's
        ``params.material.density`` (the default is PMMA's 1180).
    timings : bool
        Add ``seconds`` (wall time of every step) to the result; off by default so that
        the result, which goes into ``lens.json``, is the same on every run.

    Returns
    -------
    dict
        JSON-ready: ``files`` (name → size in bytes), ``triangles``, ``vertices``,
        ``volume_m3``, ``mass_kg``, ``density_kg_m3``, ``bounds_m`` ([[x, y, z] min,
        [x, y, z] max]), ``sheets`` (None when no SVG/DXF was asked for), ``notes``,
        ``formats``, ``process`` (its name or None), ``kerf_mm`` (the compensation
        used), ``grid`` (the coordinate grid and what putting the solid on it merged,
        see :func:`.grid.snap_solid`), ``float32_degenerate_facets`` (triangles a float32
        reader such as an STL slicer sees with zero area; 0 unless the solid could not
        go on the grid, see ``notes``), ``cutting`` (:func:`cutting_time`) and
        ``bill_of_material`` (:func:`bill_of_material`), and ``seconds`` (time per
        step) when ``timings`` is True.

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
    from ..process import SEGMENT_TOLERANCE_MAX, FabricationProcess

    if process is not None and not isinstance(process, FabricationProcess):
        raise InputError("process must be a FabricationProcess (process.get_process(name))")
    if p.kerf_mm is None:
        p = dataclasses.replace(p, kerf_mm=process.kerf * 1e3 if process is not None else 0.0)
    grid = process.segment_tolerance if process is not None else SEGMENT_TOLERANCE_MAX
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"fabrication folder {folder} does not exist; create it first")
    files, seconds, notes = {}, {}, []
    out = {"files": files, "seconds": seconds, "notes": notes, "formats": list(fm),
           "process": None if process is None else process.name, "kerf_mm": p.kerf_mm}

    def _write(name, data):
        (folder / name).write_bytes(data)
        return len(data)

    # the layout (bad parameters) and the solid (a broken solid) first: either error
    # stops everything before any file is written
    layout = None
    if "svg" in fm or "dxf" in fm:
        t = time.perf_counter()
        layout = layout_rows(geometry, p, grid_mm=grid * 1e3)
        seconds["layout"] = time.perf_counter() - t
        out["sheets"] = layout.n_sheets
        notes.extend(layout.notes)
    t = time.perf_counter()
    mesh, volume, grid_info = _solid_on_grid(geometry, grid, notes)
    decimals = grid_decimals(grid * 1e3) if grid_info["on_grid"] else 9
    # (snap_solid has refused a solid on the grid with any such triangle)
    n_degenerate = 0 if grid_info["on_grid"] else int(
        float32_degenerate(np.asarray(mesh.vertices) * 1e3, mesh.faces).sum())
    if n_degenerate:
        notes.append(f"lens.stl and lens.3mf hold {n_degenerate} triangles that a float32 "
                     "reader (slicers, admesh) sees with zero area")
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
                pieces = parts(mesh, decimals) if f in ("3mf", "obj") else parts(mesh)
                with open(folder / name, "wb") as fh:
                    for piece in pieces:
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
    out["print_pieces"] = None
    if process is not None and process.bed_size is not None:
        t = time.perf_counter()
        out["print_pieces"] = _write_pieces(mesh, geometry, process, grid, folder,
                                            [f for f in mesh_formats if f in ("stl", "3mf")],
                                            decimals, sizes, notes)
        seconds["pieces"] = time.perf_counter() - t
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
        grid=grid_info,
        float32_degenerate_facets=n_degenerate,
        cutting=cutting_time(layout, process),
        bill_of_material=bill_of_material(geometry, layout, process, volume, density),
    )
    if "note" in out["bill_of_material"]:
        notes.append(out["bill_of_material"]["note"])
    out.setdefault("sheets", None)
    if not timings:
        del out["seconds"]
    # the solid and the files' pieces are gone: give their heap pages back before the
    # caller goes on (the preview of a large lens would otherwise top them)
    mesh = v = None
    from ._memory import release_freed_memory

    release_freed_memory()
    return out


def _solid_on_grid(geometry, grid, notes):
    """Build the checked solid with its corners on the grid, or as designed where that fails.

    Returns ``(mesh, volume, info)``: the :class:`.solid.SolidMesh` (metres), its volume
    (m³); ``info`` is JSON-ready: ``grid_m``, ``on_grid``
    and the counts of :func:`.grid.snap_solid` (or ``reason`` when not on the grid).
    """
    from .._kernels import mesh_check as _kc
    from ._memory import release_freed_memory
    from .grid import snap_arrays, snap_geometry
    from .mesh import check_solid, expected_volume, lens_solid
    from .solid import SolidMesh

    try:
        g = snap_geometry(geometry, grid)
        # built in grid units, where every corner is a whole number: the noding's tests
        # (on a segment, collinear, crossing) are then exact in float64
        gi = dataclasses.replace(g, z_top=round(g.z_top / grid), rows=tuple(
            dataclasses.replace(r, vertices=np.rint(r.vertices / grid),
                                y_min=round(r.y_min / grid), y_max=round(r.y_max / grid))
            for r in g.rows))
        # (snap_outline checked every outline simple: lens_solid need not again)
        mesh = lens_solid(gi, check=False, simple=True)
        # (its closure is checked once, on the grid, by snap_solid; the volume here)
        vol_units = float(_kc.signed_volume(np.ascontiguousarray(mesh.vertices),
                                            np.ascontiguousarray(mesh.faces, dtype=np.int64)))
        if abs(vol_units - expected_volume(gi)) > 1e-9 * expected_volume(gi):
            raise GeometryError("the solid on the grid has the wrong volume")
        # (its arrays handed over: the mesh in grid units is not held while snapping)
        arrays = [np.asarray(mesh.vertices) * grid, np.asarray(mesh.faces)]
        del mesh
        release_freed_memory()
        v_m, faces, stats = snap_arrays(arrays, grid)  # (checks it closed again)
        mesh = SolidMesh(v_m, faces)
        del v_m, faces
        release_freed_memory()
        volume = stats.pop("volume_m3")
        return mesh, volume, {"on_grid": True, **stats}
    except GeometryError as exc:
        # neighbouring rows closer than the grid somewhere (a corner of one a fraction of
        # the grid from a step of the other): the grid would make them touch along an
        # edge; write the solid as designed and say so
        reason = str(exc)
    mesh = lens_solid(geometry, check=False)
    volume = check_solid(mesh, expected_volume(geometry))
    notes.append(f"the solid could not be put on the {grid * 1e6:g} µm grid of the process "
                 f"({reason}); its corners are written as designed")
    return mesh, volume, {"on_grid": False, "grid_m": grid, "reason": reason}


def cutting_time(layout, process) -> dict | None:
    """Cutting path length and time of a laser or mill, per row and in total.

    The path is every cut outline (kerf-compensated, as in ``rows.svg``) plus the bolt
    holes' circumferences; the time is the path length over the process's cutting speed.
    Engraving and the moves between parts are not counted (a few per cent of the cut on
    these long rows).

    Parameters
    ----------
    layout : SheetLayout or None
        The sheet layout (None when no SVG/DXF was written: no estimate).
    process : FabricationProcess or None

    Returns
    -------
    dict or None
        JSON-ready: ``speed_mm_s``, ``rows`` (row index), ``path_mm`` and ``seconds``
        (per row, same order), ``total_path_mm``, ``total_seconds``; ``seconds`` entries
        are None when the process has no cutting speed. None without a layout.
    """
    if layout is None:
        return None
    speed = process.cutting_speed * 1e3 if process is not None else 0.0
    rows, lengths = [], []
    for pt in sorted(layout.parts, key=lambda q: q.row):
        ring = np.asarray(pt.outline, dtype=np.float64)
        d = np.diff(np.vstack([ring, ring[:1]]), axis=0)
        length = float(np.hypot(d[:, 0], d[:, 1]).sum())
        length += sum(2 * math.pi * r for _, _, r in pt.holes)
        rows.append(int(pt.row))
        lengths.append(length)
    total = float(sum(lengths))
    return {
        "speed_mm_s": speed or None,
        "rows": rows,
        "path_mm": lengths,
        "seconds": [x / speed if speed else None for x in lengths],
        "total_path_mm": total,
        "total_seconds": total / speed if speed else None,
    }


def bill_of_material(geometry, layout, process, volume, density) -> dict:
    """List what to buy: sheets (count, size, thickness), areas, mass; printer filament.

    Parameters
    ----------
    geometry : LensGeometry
    layout : SheetLayout or None
    process : FabricationProcess or None
    volume : float
        The solid's volume, m³.
    density : float
        Material density, kg/m³.

    Returns
    -------
    dict
        JSON-ready: ``rows``, ``row_heights_mm`` (distinct row heights), ``material_mass_kg``
        (volume × density) and, with a layout, ``sheets`` (count), ``sheet_size_mm``
        ([w, h]), ``sheet_thickness_mm`` (the process's stock, or the row height),
        ``sheet_area_m2`` (all sheets), ``parts_area_m2`` (the cut parts),
        ``sheet_mass_kg`` (the sheets bought, at ``density``); for a printing process
        ``filament_volume_cm3``, ``filament_mass_kg`` (the solid, infill 100 %) and
        ``filament_length_m`` (1.75 mm filament); ``note`` when the rows are not as high
        as the process's sheet is thick.
    """
    heights = sorted({round(r.height * 1e3, 6) for r in geometry.rows})
    out = {"rows": len(geometry.rows), "row_heights_mm": heights,
           "material_mass_kg": float(volume * density)}
    if layout is not None:
        if process is not None and process.sheet_thickness is not None:
            t_mm = process.sheet_thickness * 1e3
            if any(abs(hh - t_mm) > 1e-6 for hh in heights):
                out["note"] = (
                    f"the rows are {', '.join(f'{hh:g}' for hh in heights)} mm high but the "
                    f"{process.name} process cuts them from {t_mm:g} mm sheet: design the "
                    "lens with the process so that the rows are as thick as the sheet")
        else:
            t_mm = max(heights)
        w, h = layout.sheet_width_mm, layout.sheet_height_mm
        sheet_area = layout.n_sheets * w * h * 1e-6
        parts_area = float(sum(r.area for r in geometry.rows))
        out.update(sheets=int(layout.n_sheets), sheet_size_mm=[w, h],
                   sheet_thickness_mm=t_mm, sheet_area_m2=sheet_area,
                   parts_area_m2=parts_area,
                   sheet_mass_kg=float(sheet_area * t_mm * 1e-3 * density))
    if process is not None and process.name == "print":
        filament_d = 1.75e-3
        out.update(filament_volume_cm3=float(volume * 1e6),
                   filament_mass_kg=float(volume * density),
                   filament_length_m=float(volume / (math.pi * filament_d**2 / 4)))
    return out


def _write_pieces(mesh, geometry, process, grid, folder, formats, decimals, sizes, notes):
    """Split a lens larger than the printer into pieces and write ``lens-partNN.*``.

    Returns the JSON-ready description of :func:`.pieces.split_for_bed` (with the file
    names of every piece) or None when no STL/3MF is written.
    """
    if not formats:
        return None
    from .mesh_io import MESH_PARTS
    from .pieces import split_for_bed

    pieces, info = split_for_bed(mesh, geometry, process, grid)
    notes.extend(info["notes"])
    for k, (piece, desc) in enumerate(zip(pieces, info["pieces"], strict=True)):
        desc["files"] = []
        for f in formats:
            name = f"lens-part{k + 1:02d}.{f}"
            parts = MESH_PARTS[f][1]
            data = parts(piece, decimals) if f == "3mf" else parts(piece)
            n = 0
            with open(folder / name, "wb") as fh:
                for piece_bytes in data:
                    n += fh.write(piece_bytes)
            sizes[name] = n
            desc["files"].append(name)
    if pieces:
        notes.append(f"the lens is larger than the {process.bed_size[0] * 1e3:g} × "
                     f"{process.bed_size[1] * 1e3:g} × {process.bed_size[2] * 1e3:g} mm bed: "
                     f"printed in {len(pieces)} pieces (lens-partNN files)")
    return info
