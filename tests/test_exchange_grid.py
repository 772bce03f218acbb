"""Fabrication coordinates on the process's grid (exchange.grid) and files a shop accepts.

The mesh files are read back by the tools a shop uses: trimesh, admesh (the STL checker
that PrusaSlicer's repair is built on) and PrusaSlicer's command line. Both programs are
Debian packages that ``scripts/setup.sh --test`` installs.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
import shapely
import shapely.affinity
import trimesh

from anaglyph_caustics.exchange import FabricationParameters, write_fabrication_files
from anaglyph_caustics.exchange.grid import (
    float32_degenerate,
    grid_decimals,
    snap_geometry,
    snap_outline,
    snap_solid,
)
from anaglyph_caustics.exchange.layout import layout_rows
from anaglyph_caustics.exchange.mesh import lens_solid
from anaglyph_caustics.process import get_process
from anaglyph_caustics.testing.geometry import synthetic_geometry

GRID = 1e-6


def test_grid_decimals():
    assert [grid_decimals(g) for g in (1.0, 0.1, 0.001, 0.0005, 0.00025)] == [0, 1, 3, 4, 5]


def test_snap_outline_is_on_the_grid_simple_and_closes_sub_grid_notches():
    # a 10 × 10 cell square with a slit 0.3 cells wide from its top: it closes on the grid
    g = 1e-3
    ring = np.array([[0, 0], [10, 0], [10, 10], [5.3, 10], [5.3, 3], [5.0, 3],
                     [5.0, 10], [0, 10]], dtype=float) * g
    assert shapely.Polygon(ring).is_valid
    out = snap_outline(ring, g)
    assert np.allclose(out / g, np.rint(out / g), atol=1e-9)
    assert shapely.LinearRing(out).is_ccw and shapely.Polygon(out).is_valid
    assert len(out) == 4  # the notch and the collinear corners are gone
    np.testing.assert_allclose(shapely.Polygon(out).area, 100e-6, rtol=1e-12)


def _sliver_geometry(seed=3, nm=3e-9):
    """Two rows whose bottoms differ by a few nanometres, as rounding leaves them."""
    g = synthetic_geometry(2, 15, seed=seed)
    a, b = g.rows
    v = a.vertices.copy()
    bottom = v[:, 1] < g.z_top - 1e-9
    v[bottom, 1] += np.random.default_rng(seed).uniform(-nm, nm, bottom.sum())
    b2 = dataclasses.replace(b, vertices=v, segment_kind=a.segment_kind,
                             segment_pixel=a.segment_pixel)
    return dataclasses.replace(g, rows=(a, b2))


def test_nanometre_slivers_are_degenerate_in_float32_but_not_on_the_grid():
    g = _sliver_geometry()
    exact = lens_solid(g).to_trimesh()
    assert float32_degenerate(exact.vertices * 1e3, exact.faces).sum() > 0  # the problem
    snapped, _ = snap_solid(lens_solid(snap_geometry(g, GRID)), GRID)
    assert float32_degenerate(snapped.vertices * 1e3, snapped.faces).sum() == 0
    v = np.asarray(snapped.vertices)
    np.testing.assert_allclose(v / GRID, np.rint(v / GRID), atol=1e-6)
    snapped = snapped.to_trimesh()
    assert snapped.is_watertight and snapped.is_winding_consistent
    np.testing.assert_allclose(snapped.volume, exact.volume, rtol=GRID * exact.area / exact.volume)


def _tent(c_offset):
    """A 10 mm box whose edge a-b carries a sliver triangle (a, b, c) to a corner c near it.

    Returns the mesh (metres) and the index of c.
    """
    box = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    v = np.rint(np.asarray(box.vertices) / GRID) * GRID
    f = np.asarray(box.faces).tolist()
    a, b, x = f[0]
    mid = (v[a] + v[b]) / 2
    v = np.vstack([v, mid + c_offset])
    c = len(v) - 1
    f[0] = [a, c, x]
    f.append([c, b, x])
    f.append([a, b, c])  # the sliver: its edges pair with the two halves and the neighbour
    return trimesh.Trimesh(v, np.array(f), process=False), c


@pytest.mark.parametrize("offset", [0.3e-6, -0.2e-6])
def test_snap_solid_splits_the_neighbour_of_a_collinear_triangle(offset):
    mesh, _ = _tent(np.array([0.0, 0.0, 0.0]) + offset * np.array([1.0, 1.0, 1.0]) / 3 ** 0.5)
    assert mesh.is_watertight
    out, stats = snap_solid(mesh, GRID)
    out = out.to_trimesh()
    assert stats["collinear_split"] >= 1
    assert out.is_watertight and out.is_winding_consistent
    assert float32_degenerate(out.vertices * 1e3, out.faces).sum() == 0
    np.testing.assert_allclose(out.volume, 1e-6, rtol=1e-12)  # the box, exactly


def test_snap_solid_welds_corners_closer_than_the_grid():
    box = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    v = np.rint(np.asarray(box.vertices) / GRID) * GRID
    f = np.asarray(box.faces).tolist()
    a, b, x = f[0]
    c_pos = v[a] + 0.2 * GRID * (v[b] - v[a]) / np.linalg.norm(v[b] - v[a])
    v = np.vstack([v, c_pos + [0.0, 0.0, 0.1 * GRID]])
    c = len(v) - 1
    f[0] = [a, c, x]
    f.append([c, b, x])
    f.append([a, b, c])
    mesh = trimesh.Trimesh(v, np.array(f), process=False)
    out, stats = snap_solid(mesh, GRID)
    out = out.to_trimesh()
    assert stats["vertices_welded"] == 1 and stats["triangles_collapsed"] == 2
    assert len(out.faces) == 12 and out.is_watertight and out.is_winding_consistent


def test_the_process_kerf_compensates_unless_the_user_sets_one(tmp_path):
    g = synthetic_geometry(3, 10, seed=2)
    laser = get_process("laser")
    info = write_fabrication_files(g, tmp_path, formats=("svg",), process=laser)
    assert info["kerf_mm"] == pytest.approx(0.3)
    own = write_fabrication_files(g, tmp_path, formats=("svg",), process=laser,
                                  params=FabricationParameters(kerf_mm=0.0, formats=("svg",)))
    assert own["kerf_mm"] == 0.0
    # the compensated outline is the designed one grown by half the beam: area + ½ kerf ×
    # perimeter (mitred corners add a little; narrow notches that close take some away)
    comp = layout_rows(g, FabricationParameters(kerf_mm=0.3), grid_mm=1e-3)
    plain = layout_rows(g, FabricationParameters(kerf_mm=0.0), grid_mm=1e-3)
    for pc, pp in zip(comp.parts, plain.parts, strict=True):
        ref = shapely.Polygon(pp.outline).buffer(0.15, join_style="mitre", mitre_limit=10.0)
        got = shapely.Polygon(pc.outline)
        # the two parts sit at different places on the sheet: align their corners
        dx, dy = np.subtract(got.bounds[:2], ref.bounds[:2])
        ref = shapely.affinity.translate(ref, dx, dy)
        assert got.symmetric_difference(ref).area < 1e-3 * ref.area
        assert got.area > shapely.Polygon(pp.outline).area
    assert info["cutting"]["total_path_mm"] > own["cutting"]["total_path_mm"] * 0.9


def test_cutting_time_is_the_path_over_the_speed(tmp_path):
    g = synthetic_geometry(3, 10, seed=2)
    laser = get_process("laser")
    p = FabricationParameters(formats=("svg",))
    info = write_fabrication_files(g, tmp_path, params=p, process=laser)
    lay = layout_rows(g, dataclasses.replace(p, kerf_mm=0.3), grid_mm=1e-3)
    cut = info["cutting"]
    for k, pt in enumerate(sorted(lay.parts, key=lambda q: q.row)):
        length = shapely.LinearRing(pt.outline).length  # an independent perimeter
        np.testing.assert_allclose(cut["path_mm"][k], length, rtol=1e-12)
        np.testing.assert_allclose(cut["seconds"][k], length / 5.0, rtol=1e-12)
    np.testing.assert_allclose(cut["total_seconds"], sum(cut["path_mm"]) / 5.0, rtol=1e-12)
    # the preset's speed and the paper's "around 6 minutes" for a row of about 1.8 m
    assert 1800.0 / cut["speed_mm_s"] / 60 == pytest.approx(6.0)


def test_bill_of_material_uses_the_material_density(tmp_path):
    g = synthetic_geometry(3, 10, seed=2)
    info = write_fabrication_files(g, tmp_path, formats=("svg",), density=2510.0,
                                   process=get_process("laser"))
    bom = info["bill_of_material"]
    assert info["mass_kg"] == pytest.approx(info["volume_m3"] * 2510.0, rel=1e-12)
    assert bom["sheets"] == info["sheets"] == 1
    assert bom["sheet_thickness_mm"] == 4.0 and bom["sheet_size_mm"] == [600.0, 400.0]
    assert bom["sheet_mass_kg"] == pytest.approx(0.6 * 0.4 * 0.004 * 2510.0)
    np.testing.assert_allclose(bom["parts_area_m2"], sum(r.area for r in g.rows))
    printed = write_fabrication_files(g, tmp_path, formats=("stl",),
                                      process=get_process("print"))["bill_of_material"]
    np.testing.assert_allclose(printed["filament_volume_cm3"],
                               printed["material_mass_kg"] / 1180.0 * 1e6)
    assert "sheets" not in printed


# ------------------------------------------------------------------ the tools of a shop
@pytest.fixture(scope="module")
def small_lens(tmp_path_factory):
    """The circle example at 48 px, designed and built with a 0.15 mm minimum feature."""
    from anaglyph_caustics import design, examples, geometry
    from anaglyph_caustics.geometry import GeometryParameters

    inten, cue, info = examples.load_example("circle", width=48)
    d = design.design(inten, cue, cue_kind=info["cue_kind"])
    g = geometry.build_geometry(d, GeometryParameters(min_feature=0.15e-3))
    folder = tmp_path_factory.mktemp("shop")
    info = write_fabrication_files(g, folder, formats=("stl", "3mf"),
                                   process=get_process("laser"))
    exact = lens_solid(g)
    return folder, info, exact


def test_small_lens_is_on_the_grid_and_reads_back_watertight(small_lens):
    folder, info, exact = small_lens
    assert info["grid"]["on_grid"] and info["float32_degenerate_facets"] == 0
    # the as-designed solid has float32-degenerate facets: the grid is what removes them
    assert float32_degenerate(exact.vertices * 1e3, exact.faces).sum() > 0
    for name in ("lens.stl", "lens.3mf"):
        m = trimesh.load(folder / name, force="mesh")  # merges the STL's corners
        assert m.is_watertight and m.is_winding_consistent, name
        np.testing.assert_allclose(m.volume, info["volume_m3"] * 1e9, rtol=1e-5)


def _tool(name):
    path = shutil.which(name)
    if path is None:  # CI installs both (scripts/setup.sh --test): there, a missing one fails
        msg = f"{name} is not installed (scripts/setup.sh --test installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def test_admesh_finds_nothing_to_repair(small_lens):
    folder, info, _ = small_lens
    # (admesh echoes the 80-byte header unterminated: decode leniently)
    out = subprocess.run([_tool("admesh"), str(folder / "lens.stl")], capture_output=True,
                         check=True, timeout=300).stdout.decode("utf-8", "replace")

    def field(label):
        return int(re.search(rf"{label}\s*:\s*(\d+)", out).group(1))

    assert field("Degenerate facets") == 0
    for label in ("Facets removed", "Facets added", "Facets reversed", "Backwards edges",
                  "Edges fixed", "Normals fixed", "Number of parts"):
        assert field(label) == (1 if label == "Number of parts" else 0), label
    assert re.search(r"Total disconnected facets\s*:\s*0\s+0", out)


@pytest.mark.parametrize("name", ["lens.stl", "lens.3mf"])
def test_prusaslicer_reads_a_manifold_true_mm_solid(small_lens, name):
    folder, info, _ = small_lens
    res = subprocess.run([_tool("prusa-slicer"), "--info", str(folder / name)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    fields = dict(re.findall(r"^(\w+) = (.*)$", res.stdout, flags=re.M))
    assert fields["manifold"] == "yes"
    # a repair would list what it did (degenerate_facets, facets_removed, ...)
    for key in ("open_edges", "degenerate_facets", "facets_removed", "facets_reversed",
                "backwards_edges", "edges_fixed"):
        assert key not in fields, (key, fields)
    assert int(fields["number_of_facets"]) == info["triangles"]
    lo, hi = np.array(info["bounds_m"]) * 1e3
    size = [float(fields[f"size_{a}"]) for a in "xyz"]
    np.testing.assert_allclose(size, hi - lo, atol=1e-4)  # float32 at 200 mm: 15 nm
    np.testing.assert_allclose(float(fields["volume"]), info["volume_m3"] * 1e9, rtol=1e-4)


# ------------------------------------------------------------------ printing in pieces
def test_a_lens_wider_than_the_bed_is_printed_in_pieces_with_pin_holes(tmp_path):
    g = synthetic_geometry(3, 12, seed=4)  # 60 mm wide, rows 4 mm deep, 6 mm solid band
    printer = get_process("print", bed_size=(0.035, 0.05, 0.2))
    info = write_fabrication_files(g, tmp_path, formats=("stl", "3mf"), process=printer)
    pp = info["print_pieces"]
    assert len(pp["x_cuts_m"]) == 1 and pp["y_cuts_m"] == [] and len(pp["pieces"]) == 2
    assert pp["pin_holes"] == 2  # two along the 12 mm of stacked rows
    total = 0.0
    for k, piece in enumerate(pp["pieces"]):
        for ext in ("stl", "3mf"):
            name = f"lens-part{k + 1:02d}.{ext}"
            assert name in info["files"] and name in piece["files"]
            m = trimesh.load(tmp_path / name, force="mesh")
            assert m.is_watertight and m.is_winding_consistent, name
            assert np.all(m.extents <= np.array([35.0, 50.0, 200.0]) + 1e-6)
            np.testing.assert_allclose(m.extents, piece["size_mm"], atol=1e-4)
        total += piece["volume_m3"]
    # the pieces are the lens less the holes: 2 holes of 8 mm length at 1.9 mm (24-gon)
    r = 0.95e-3
    hole = 24 / 2 * r * r * math.sin(2 * math.pi / 24) * 8e-3
    # (the holes' corners go on the 1 µm grid: the volume moves by at most the grid times
    # the holes' and cut faces' area)
    moved = GRID * (2 * 2 * math.pi * r * 8e-3 + 2 * 0.012 * 0.010)
    np.testing.assert_allclose(total, info["volume_m3"] - 2 * hole, atol=moved)


def test_the_x_cut_avoids_facets_and_the_holes_stay_in_the_solid_band():
    from anaglyph_caustics.exchange.layout import bottom_floor
    from anaglyph_caustics.exchange.pieces import PIN_HOLE_DIAMETER, plan_cuts
    from anaglyph_caustics.geometry_types import SEG_FACET

    g = synthetic_geometry(3, 12, seed=4)
    (c,) = plan_cuts(g, 0.035, GRID)
    x0 = min(r.vertices[:, 0].min() for r in g.rows)
    x1 = max(r.vertices[:, 0].max() for r in g.rows)
    assert c - x0 <= 0.035 and x1 - c <= 0.035
    # the chosen x cuts no more facets than any other x in the allowed window
    def facets_at(x):
        n = 0
        for r in g.rows:
            v, k = r.vertices, r.segment_kind
            a, b = v[:, 0], np.roll(v[:, 0], -1)
            n += int(np.sum((k == SEG_FACET) & (np.minimum(a, b) <= x) & (np.maximum(a, b) >= x)))
        return n

    window = np.linspace(x1 - 0.035, x0 + 0.035, 201)
    assert facets_at(c) <= min(facets_at(x) for x in window)
    floor = bottom_floor(g, c - 4e-3, c + 4e-3)
    assert g.z_top - floor >= PIN_HOLE_DIAMETER + 2 * 0.8e-3


def test_a_lens_deeper_than_the_printer_is_tall_is_cut_between_rows(tmp_path):
    g = synthetic_geometry(3, 8, seed=5)  # 12 mm of rows, 4 mm each
    printer = get_process("print", bed_size=(0.25, 0.21, 0.009))
    info = write_fabrication_files(g, tmp_path, formats=("stl",), process=printer)
    pp = info["print_pieces"]
    assert pp["x_cuts_m"] == [] and len(pp["y_cuts_m"]) == 1
    assert [p["size_mm"][2] for p in pp["pieces"]] == pytest.approx([8.0, 4.0])
    assert pp["pin_holes"] == 0


def test_rows_thinner_than_the_process_sheet_get_a_note(tmp_path):
    g = synthetic_geometry(2, 8, seed=1)  # rows 4 mm high
    info = write_fabrication_files(g, tmp_path, formats=("svg",),
                                   process=get_process("laser", sheet_thickness=3e-3))
    assert "3 mm sheet" in info["bill_of_material"]["note"]
    assert info["bill_of_material"]["note"] in info["notes"]
    same = write_fabrication_files(g, tmp_path, formats=("svg",), process=get_process("laser"))
    assert "note" not in same["bill_of_material"]


def _admesh_degenerate(path):
    out = subprocess.run([_tool("admesh"), str(path)], capture_output=True, check=True,
                         timeout=300).stdout.decode("utf-8", "replace")
    return int(re.search(r"Degenerate facets\s*:\s*(\d+)", out).group(1))


def test_admesh_sees_the_slivers_of_the_exact_solid_and_none_in_the_written_one(tmp_path):
    from anaglyph_caustics.exchange.mesh_io import export_stl

    g = _sliver_geometry()
    (tmp_path / "exact.stl").write_bytes(export_stl(lens_solid(g)))
    assert _admesh_degenerate(tmp_path / "exact.stl") > 0  # what the grid is there for
    write_fabrication_files(g, tmp_path, formats=("stl",))
    assert _admesh_degenerate(tmp_path / "lens.stl") == 0


def _step_rows(x_down, x_up):
    """Two rows: the lower one steps down at ``x_down``, the upper one up at ``x_up``."""
    from anaglyph_caustics.geometry_types import LensGeometry, RowProfile

    def row(k, pts, y0):
        v = np.array(pts, dtype=float)
        return RowProfile(row=k, vertices=v, segment_kind=np.zeros(len(v), np.int8),
                          segment_pixel=np.full(len(v), -1, np.int32), y_min=y0,
                          y_max=y0 + 0.004)

    a = row(1, [(-0.01, 0.203), (x_down, 0.203), (x_down, 0.200), (0.01, 0.200),
                (0.01, 0.21), (-0.01, 0.21)], 0.0)
    b = row(0, [(-0.01, 0.2005), (x_up, 0.2005), (x_up, 0.2035), (0.01, 0.2035),
                (0.01, 0.21), (-0.01, 0.21)], 0.004)
    return LensGeometry(rows=(a, b), z_top=0.21)


def test_opposite_steps_a_fraction_of_the_grid_apart_stay_apart(tmp_path):
    # 0.3 µm apart; both round to x = 1234 µm
    g = _step_rows(1.2341e-3, 1.2344e-3)
    exact = lens_solid(g).to_trimesh()  # a manifold: a 0.3 µm strip joins the rows
    assert exact.is_watertight
    rounded = dataclasses.replace(g, rows=tuple(
        dataclasses.replace(r, vertices=np.rint(r.vertices / GRID) * GRID) for r in g.rows))
    with pytest.raises(Exception, match="meet along an edge"):
        lens_solid(rounded)  # plain rounding joins the steps: not a manifold
    snapped = snap_geometry(g, GRID)
    xs = [sorted(set(np.round(r.vertices[:, 0] / GRID).astype(int)) - {-10000, 10000})
          for r in sorted(snapped.rows, key=lambda r: r.y_min)]
    assert xs == [[1234], [1235]]  # the upper row's step moved to its side of the lower one
    info = write_fabrication_files(g, tmp_path, formats=("stl",))
    assert info["grid"]["on_grid"] and info["float32_degenerate_facets"] == 0
    m = trimesh.load(tmp_path / "lens.stl", force="mesh")
    assert m.is_watertight and m.is_winding_consistent


def test_face_kernels_agree_with_numpy():
    from anaglyph_caustics._kernels import mesh_check as _kc

    rng = np.random.default_rng(7)
    P = rng.integers(-3, 4, size=(40, 3)).astype(np.int64)  # small range: many collinear
    f = np.array([rng.choice(40, 3, replace=False) for _ in range(2000)], dtype=np.int64)
    ref = ~np.any(np.cross(P[f[:, 1]] - P[f[:, 0]], P[f[:, 2]] - P[f[:, 0]]) != 0, axis=1)
    assert ref.any() and not ref.all()
    np.testing.assert_array_equal(_kc.zero_area_faces(P, f), ref)
    # float32: corners 5 nm apart at 200 mm collapse, 5 µm apart do not
    v = np.array([[200.0, 0, 0], [200.000005, 0, 0], [200.0, 1.0, 0], [200.005, 0, 0]])
    faces = np.array([[0, 1, 2], [0, 3, 2]], dtype=np.int64)
    v32 = v.astype(np.float32).astype(np.float64)
    ref32 = ~np.any(np.cross(v32[faces[:, 1]] - v32[faces[:, 0]],
                             v32[faces[:, 2]] - v32[faces[:, 0]]) != 0, axis=1)
    np.testing.assert_array_equal(float32_degenerate(v, faces), ref32)
    assert list(ref32) == [True, False]


def test_snap_arrays_in_place_equals_snap_solid_and_leaves_the_mesh_alone():
    """snap_arrays overwrites the faces it is handed (remapped, compacted, split in place);
    snap_solid copies them first: the input mesh is unchanged and both give the same
    solid."""
    from anaglyph_caustics.exchange import grid as grid_mod

    mesh, _ = _tent(np.array([0.3e-6, 0.3e-6, 0.3e-6]) / 3 ** 0.5)
    v0, f0 = np.array(mesh.vertices), np.array(mesh.faces)
    out, stats = snap_solid(mesh, GRID)
    np.testing.assert_array_equal(mesh.faces, f0)  # the caller's mesh is not touched
    np.testing.assert_array_equal(mesh.vertices, v0)
    arrays = [v0.copy(), f0.copy()]
    verts, faces, stats2 = grid_mod.snap_arrays(arrays, GRID)
    assert arrays == [] and stats2 == stats and stats["collinear_split"] >= 1
    np.testing.assert_array_equal(verts, out.vertices)
    np.testing.assert_array_equal(faces, out.faces)


def test_nearest_corner_search_gives_the_k_d_trees_answer():
    """_nearest (a window on x) answers as cKDTree(a).query: snapped corners near their
    originals, points far from every corner (the tree's fallback) and exact ties."""
    from scipy.spatial import cKDTree

    from anaglyph_caustics.exchange import grid as grid_mod

    rng = np.random.default_rng(5)
    a = rng.uniform(0, 1e-3, size=(2000, 2))
    near = np.rint(a[:300] / GRID) * GRID  # each within a grid cell of its corner
    far = rng.uniform(0, 1e-3, size=(100, 2))  # mostly no corner within 2 cells
    ties = np.array([[0.5, 0.5], [2.0, 0.0]])
    a_t = np.vstack([a, [[0.5 - 1e-6, 0.5], [0.5 + 1e-6, 0.5], [2.0, 1e-6], [2.0, -1e-6]]])
    for corners, q in ((a, near), (a, far), (a_t, ties), (a_t, np.vstack([near, ties]))):
        got = grid_mod._nearest(corners, q, 2 * GRID)
        np.testing.assert_array_equal(got, cKDTree(corners).query(q)[1])
