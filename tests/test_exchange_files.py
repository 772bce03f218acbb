"""write_fabrication_files and the solid's file formats (exchange.fabrication, mesh_io)."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import trimesh

from anaglyph_caustics.errors import GeometryError, InputError
from anaglyph_caustics.exchange import (
    DEFAULT_FORMATS,
    FORMATS,
    FabricationParameters,
    write_fabrication_files,
)
from anaglyph_caustics.exchange import mesh as mesh_mod
from anaglyph_caustics.exchange.mesh import expected_volume, lens_solid
from anaglyph_caustics.exchange.mesh_io import export_ply, export_stl
from anaglyph_caustics.exchange.solid import SolidMesh
from anaglyph_caustics.testing.geometry import synthetic_geometry


@pytest.fixture(scope="module")
def geometry():
    return synthetic_geometry(4, 15, seed=11)


#: The fabrication grid without a process (1 µm), metres.
GRID = 1e-6


def grid_rtol(geometry):
    """Largest relative volume change of putting the solid on the grid: every corner moves
    by at most half a grid diagonal, so the volume by at most the grid times the area."""
    m = lens_solid(geometry).to_trimesh()
    return GRID * m.area / m.volume


@pytest.fixture(scope="module")
def written(geometry, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fab")
    info = write_fabrication_files(geometry, folder, formats=FORMATS)
    return folder, info


def test_all_files_are_written_and_reported(written, geometry):
    folder, info = written
    names = {"rows.svg", "rows.dxf", "lens.stl", "lens.3mf", "lens.ply", "lens.obj"}
    assert set(info["files"]) == names
    for name, size in info["files"].items():
        assert (folder / name).stat().st_size == size > 0
    vol = expected_volume(geometry)
    np.testing.assert_allclose(info["volume_m3"], vol, rtol=grid_rtol(geometry))
    np.testing.assert_allclose(info["mass_kg"], 1180.0 * info["volume_m3"], rtol=1e-12)
    assert info["grid"]["on_grid"] and info["float32_degenerate_facets"] == 0
    assert info["sheets"] == 1
    assert "seconds" not in info  # the result goes into lens.json: no run-dependent data
    lo, hi = np.array(info["bounds_m"])
    allv = np.concatenate([r.vertices for r in geometry.rows])
    np.testing.assert_allclose(lo[[0, 2]], allv.min(axis=0), atol=GRID / 2)
    np.testing.assert_allclose(hi[[0, 2]], allv.max(axis=0), atol=GRID / 2)
    np.testing.assert_allclose([lo[1], hi[1]], [min(r.y_min for r in geometry.rows),
                                                max(r.y_max for r in geometry.rows)])


@pytest.mark.parametrize("name,rtol", [("lens.stl", 1e-5), ("lens.3mf", 1e-9),
                                       ("lens.ply", 1e-12), ("lens.obj", 1e-9)])
def test_files_read_back_as_the_same_solid_in_millimetres(written, geometry, name, rtol):
    folder, info = written
    m = trimesh.load(folder / name, force="mesh", process=False)
    assert len(m.faces) == info["triangles"]
    np.testing.assert_allclose(m.volume, info["volume_m3"] * 1e9, rtol=rtol)
    np.testing.assert_allclose(m.volume, expected_volume(geometry) * 1e9,
                               rtol=grid_rtol(geometry))
    np.testing.assert_allclose(m.bounds, np.array(info["bounds_m"]) * 1e3, rtol=1e-7)
    if name != "lens.stl":  # STL has no shared vertices; the others are indexed
        m = trimesh.load(folder / name, force="mesh")
        assert m.is_watertight and m.is_winding_consistent


def test_3mf_declares_millimetres_and_is_deterministic(written, geometry, tmp_path):
    folder, _ = written
    with zipfile.ZipFile(folder / "lens.3mf") as z:
        model = z.read("3D/3dmodel.model").decode()
        assert 'unit="millimeter"' in model
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in z.infolist())
    write_fabrication_files(geometry, tmp_path, formats=FORMATS)
    for name in ("rows.svg", "rows.dxf", "lens.stl", "lens.3mf", "lens.ply", "lens.obj"):
        assert (tmp_path / name).read_bytes() == (folder / name).read_bytes(), name


def test_stl_normals_point_outwards(geometry):
    mesh = lens_solid(geometry)
    data = export_stl(mesh)
    assert len(data) == 84 + 50 * len(mesh.faces)
    rec = np.frombuffer(data[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    # the normal of the corners as stored (float32), as a reader recomputes it
    v = rec["v"].astype(np.float64)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    np.testing.assert_allclose(rec["n"], n, atol=1e-6)
    # and outward: within a few milliradians of the exact normal (slim triangles turn a
    # little when their corners are rounded to float32)
    assert np.einsum("ij,ij->i", rec["n"], mesh.to_trimesh().face_normals).min() > 0.999
    ply = export_ply(mesh)
    assert ply.startswith(b"ply\nformat binary_little_endian 1.0\n")


def test_formats_subset_and_none(geometry, tmp_path):
    a = tmp_path / "a"
    a.mkdir()
    info = write_fabrication_files(geometry, a, formats=["svg", "STL"])
    assert sorted(p.name for p in a.iterdir()) == ["lens.stl", "rows.svg"]
    assert info["triangles"] > 0
    b = tmp_path / "b"
    b.mkdir()
    info = write_fabrication_files(geometry, b, params=FabricationParameters(formats=()))
    assert list(b.iterdir()) == [] and info["files"] == {}
    assert info["volume_m3"] > 0
    assert set(FORMATS) == {"svg", "dxf", "stl", "3mf", "ply", "obj"}
    # by default the files a laser, a mill's CAM and a slicer take; ply and obj on request
    c = tmp_path / "c"
    c.mkdir()
    info = write_fabrication_files(geometry, c)
    assert FabricationParameters().formats == DEFAULT_FORMATS == ("svg", "dxf", "stl", "3mf")
    assert set(info["files"]) == {"rows.svg", "rows.dxf", "lens.stl", "lens.3mf"}


def test_several_sheets_also_get_one_svg_each(tmp_path):
    g = synthetic_geometry(30, 4, seed=0)
    p = FabricationParameters(sheet_width_mm=100, sheet_height_mm=60, formats=("svg",))
    info = write_fabrication_files(g, tmp_path, params=p)
    assert info["sheets"] > 1
    assert sorted(info["files"]) == ["rows-sheet%02d.svg" % (s + 1) for s in
                                     range(info["sheets"])] + ["rows.svg"]


def test_bad_arguments_raise_input_error(geometry, tmp_path):
    with pytest.raises(InputError, match="unknown"):
        write_fabrication_files(geometry, tmp_path, formats=["step"])
    with pytest.raises(InputError, match="density"):
        write_fabrication_files(geometry, tmp_path, density=-1.0)
    with pytest.raises(InputError, match="does not exist"):
        write_fabrication_files(geometry, tmp_path / "missing")
    with pytest.raises(InputError, match="FabricationParameters"):
        write_fabrication_files(geometry, tmp_path, params={"kerf_mm": 0.1})


def test_a_broken_solid_is_not_written(geometry, tmp_path, monkeypatch):
    real = mesh_mod.lens_solid

    def broken(g, *, check=True, simple=False):
        m = real(g, check=False, simple=simple)
        return SolidMesh(m.vertices, m.faces[:-1])

    monkeypatch.setattr(mesh_mod, "lens_solid", broken)
    with pytest.raises(GeometryError, match="watertight"):
        write_fabrication_files(geometry, tmp_path, formats=["stl", "obj"])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("backend", ["default", "zlib"])
def test_3mf_deflated_in_many_pieces_reads_back(geometry, monkeypatch, backend):
    import zlib

    from anaglyph_caustics.exchange import mesh_io

    mesh = lens_solid(geometry)
    whole = mesh_io.export_3mf(mesh)
    monkeypatch.setattr(mesh_io, "ZIP_CHUNK", 997)  # many pieces, odd boundaries
    if backend == "zlib":
        monkeypatch.setattr(mesh_io, "_deflate_backend", lambda: zlib)
    data = mesh_io.export_3mf(mesh)
    import io

    with zipfile.ZipFile(io.BytesIO(data)) as z, zipfile.ZipFile(io.BytesIO(whole)) as w:
        assert z.testzip() is None  # every member's CRC and sizes check out
        assert z.namelist() == w.namelist()
        for name in z.namelist():
            assert z.read(name) == w.read(name)
    model = zipfile.ZipFile(io.BytesIO(data)).read("3D/3dmodel.model").decode()
    assert model.count("<triangle ") == len(mesh.faces)
    assert model.count("<vertex ") == len(mesh.vertices)


def test_files_written_piecewise_equal_the_exporters_bytes(written, geometry):
    from anaglyph_caustics.exchange.fabrication import _solid_on_grid
    from anaglyph_caustics.exchange.mesh_io import MESH_WRITERS

    folder, _ = written
    mesh, _, info = _solid_on_grid(geometry, GRID, [])
    assert info["on_grid"]
    for fmt, (name, writer) in MESH_WRITERS.items():
        data = writer(mesh, 3) if fmt in ("3mf", "obj") else writer(mesh)
        assert (folder / name).read_bytes() == data, fmt


def test_mesh_files_made_in_small_pieces_have_the_same_bytes(geometry, monkeypatch):
    """The writers make every file a fixed number of rows at a time; the bytes do not
    depend on that number (here 7 rows a piece against the default)."""
    from anaglyph_caustics.exchange import mesh_io

    mesh = lens_solid(geometry)
    whole = {f: w(mesh) for f, (_, w) in mesh_io.MESH_WRITERS.items()}
    monkeypatch.setattr(mesh_io, "CHUNK_ROWS", 7)
    n_pieces = sum(1 for _ in mesh_io.stl_parts(mesh))
    assert n_pieces == 2 + -(-len(mesh.faces) // 7)  # header, count, the record pieces
    for f, (_, w) in mesh_io.MESH_WRITERS.items():
        assert w(mesh) == whole[f], f


def test_writing_every_file_does_not_import_trimesh(tmp_path):
    """The fabrication path holds the solid as SolidMesh; trimesh is for Lens.solid."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from anaglyph_caustics.exchange import write_fabrication_files\n"
        "from anaglyph_caustics.process import get_process\n"
        "from anaglyph_caustics.testing.geometry import synthetic_geometry\n"
        "g = synthetic_geometry(4, 15, seed=11)\n"
        f"write_fabrication_files(g, {str(tmp_path)!r}, process=get_process('print', "
        "bed_size=(0.04, 0.2, 0.2)))\n"
        "import os; print(sorted(os.listdir(" + repr(str(tmp_path)) + ")))\n"
        "print('trimesh' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    files, imported = out.stdout.strip().splitlines()
    assert "lens-part01.stl" in files and "rows.dxf" in files  # printed in pieces too
    assert imported == "False"
