"""The Lens object: load, save, export, simulate, report, and the path the CLI takes."""

import json

import numpy as np
import pytest

from anaglyph_caustics import Lens, api, cli
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.exchange.lens_folder import read_lens_folder
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tracer import TraceLens, trace

FEW = SimulationParameters(photons=20_000, seed=5, batch_size=20_000)


@pytest.fixture(scope="module")
def demo_folder(tmp_path_factory):
    """A small demo folder: design, fabrication files, simulation and report."""
    out = tmp_path_factory.mktemp("lens") / "demo"
    api.demo(out, width=12, simulation=FEW)
    return out


@pytest.fixture(scope="module")
def small_lens():
    from anaglyph_caustics.examples import load_example

    inten, cue, info = load_example("circle", width=8)
    return Lens.from_arrays(inten, cue, cue_kind=info["cue_kind"])


def test_load_simulate_on_the_demo_folder_writes_the_simulation(demo_folder):
    lens = Lens.load(demo_folder)
    assert lens.folder == demo_folder and lens.shape[1] == 12  # the width asked for
    before = json.loads((demo_folder / "simulation" / "metrics.json").read_text())
    m = lens.simulate(SimulationParameters(photons=30_000, seed=9, batch_size=30_000))
    after = json.loads((demo_folder / "simulation" / "metrics.json").read_text())
    assert m["photons"]["emitted"] == after["photons"]["emitted"] == 30_000
    assert before["photons"]["emitted"] == 20_000
    assert {"caustic.png", "anaglyph.png", "metrics.json"} <= set(m["files"])
    assert 0.0 < m["light_throughput"] <= 1.0


def test_the_cli_simulates_and_reports_through_lens(demo_folder, monkeypatch, capsys):
    calls = []
    real_sim, real_report = Lens.simulate, Lens.report

    def sim(self, *a, **kw):
        calls.append(("simulate", self.folder))
        return real_sim(self, *a, **kw)

    def rep(self, *a, **kw):
        calls.append(("report", self.folder))
        return real_report(self, *a, **kw)

    monkeypatch.setattr(Lens, "simulate", sim)
    monkeypatch.setattr(Lens, "report", rep)
    assert cli.main(["simulate", str(demo_folder), "--photons", "20000", "--seed", "2",
                     "-q"]) == 0
    assert cli.main(["report", str(demo_folder), "-q"]) == 0
    assert calls == [("simulate", demo_folder), ("report", demo_folder)]
    metrics = json.loads((demo_folder / "simulation" / "metrics.json").read_text())
    assert metrics["parameters"]["seed"] == 2
    # the folder-level functions are the same wrappers
    api.report(demo_folder)
    assert calls[-1] == ("report", demo_folder)


def test_save_and_load_give_back_the_same_lens(small_lens, tmp_path):
    path = small_lens.save(tmp_path / "lens", formats=("svg", "stl"))
    assert small_lens.folder == path
    back = Lens.load(path)
    for name in ("alpha", "prism_x", "prism_width", "target_intensity", "target_disparity"):
        np.testing.assert_array_equal(getattr(back.design, name),
                                      getattr(small_lens.design, name))
    assert len(back.geometry.rows) == len(small_lens.geometry.rows)
    for a, b in zip(back.geometry.rows, small_lens.geometry.rows, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    assert back.records["cue_kind"] == small_lens.records["cue_kind"]
    assert set(back.records["fabrication"]["files"]) == {"rows.svg", "lens.stl"}
    with pytest.raises(InputError, match="exists"):
        small_lens.save(path)


def test_the_demo_writes_the_bytes_design_writes(demo_folder, tmp_path):
    """The demo writes its fabrication files in a thread beside the simulation, and
    lens.json twice (before and after them): the folder's lens files are those that
    design writes in one go."""
    from anaglyph_caustics.parameters import DesignParameters

    out = api.design_lens(example="motorcycle", width=12, out=tmp_path / "design",
                          params=DesignParameters(intensity_encoding="srgb"))
    names = sorted(p.name for p in out.iterdir() if p.is_file() and p.name != "run.json")
    assert {"lens.json", "lens.npz", "lens.stl", "lens.3mf", "rows.svg", "rows.dxf",
            "preview.png", "history.json"} <= set(names)
    for name in names:
        assert (demo_folder / name).read_bytes() == (out / name).read_bytes(), name
    run = json.loads((demo_folder / "run.json").read_text())
    assert run["fabrication"] == json.loads((out / "run.json").read_text())["fabrication"]
    assert {"fabrication files", "preview", "simulation"} <= set(run["stage_seconds"])


def test_a_large_lens_writes_its_files_after_the_simulation_with_the_same_bytes(
        demo_folder, tmp_path, monkeypatch):
    monkeypatch.setattr(api, "BESIDE_MAX_VERTICES", 0)  # every lens counts as large
    out = api.demo(tmp_path / "serial", width=12, simulation=FEW)
    for name in ("lens.json", "lens.npz", "lens.stl", "rows.dxf", "preview.png"):
        assert (out / name).read_bytes() == (demo_folder / name).read_bytes(), name
    assert (out / "report.html").is_file()


def test_reread_records_gives_the_document_a_fresh_read_gives(demo_folder):
    lens = Lens.load(demo_folder)
    fresh = read_lens_folder(demo_folder)
    lens._document["fabrication"] = None  # as the demo's lens.json before its files
    lens.records = {}
    lens._reread_records()
    assert list(lens._document) == list(fresh.document)
    assert lens.records == fresh.records and lens.records["fabrication"]["files"]
    for k, v in fresh.document.items():
        if k in fresh.records:
            assert lens._document[k] == v, k
        else:  # the design's arrays are the objects read before, not read again
            assert lens._document[k] is not None


def test_export_writes_the_bytes_design_writes(demo_folder, tmp_path):
    lens = Lens.load(demo_folder)
    for suffix, name in ((".stl", "lens.stl"), (".svg", "rows.svg")):
        out = lens.export(tmp_path / f"x{suffix}")
        assert out.read_bytes() == (demo_folder / name).read_bytes(), suffix
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.stl", "x.svg"]
    with pytest.raises(InputError, match="ending in"):
        lens.export(tmp_path / "x.step")


def test_export_files_writes_the_formats_design_leaves_out(demo_folder, tmp_path):
    from anaglyph_caustics.exchange import write_fabrication_files

    lens = Lens.load(demo_folder)
    assert not (demo_folder / "lens.obj").exists()  # not a default format
    out = lens.export_files([tmp_path / "a.obj", tmp_path / "b.ply", tmp_path / "c.dxf"])
    assert [p.name for p in out] == ["a.obj", "b.ply", "c.dxf"]
    # the bytes of the same lens written with those formats in one folder
    ref = tmp_path / "ref"
    ref.mkdir()
    fab, proc = lens._fabrication(None, None)
    write_fabrication_files(lens.geometry, ref, params=fab, formats=("obj", "ply"),
                            process=proc, density=lens.design.params.material.density)
    assert out[0].read_bytes() == (ref / "lens.obj").read_bytes()
    assert out[1].read_bytes() == (ref / "lens.ply").read_bytes()
    assert out[2].read_bytes() == (demo_folder / "rows.dxf").read_bytes()
    with pytest.raises(InputError, match="one file per format"):
        lens.export_files([tmp_path / "d.stl", tmp_path / "e.STL"])
    with pytest.raises(InputError, match="ending in"):
        lens.export_files([tmp_path / "f.stl", tmp_path / "g.step"])
    # nothing written when one path is refused
    assert not (tmp_path / "d.stl").exists() and not (tmp_path / "f.stl").exists()


def test_solid_is_cached_and_holds_the_rows_volume(small_lens):
    from anaglyph_caustics.exchange.mesh import expected_volume

    solid = small_lens.solid
    assert solid is small_lens.solid and solid.is_watertight
    # the rows' outline areas × heights, summed independently of the mesh
    vol = sum(abs(r.area) * r.height for r in small_lens.geometry.rows)
    assert solid.volume == pytest.approx(vol, rel=1e-9)
    assert expected_volume(small_lens.geometry) == pytest.approx(vol, rel=1e-9)
    verts, kind, pix, start, row_index, y_range = small_lens.flat_arrays
    assert start[-1] == len(verts) == sum(len(r.vertices) for r in small_lens.geometry.rows)


def test_a_lens_without_a_folder_says_to_save_it(small_lens):
    fresh = Lens(small_lens.design, small_lens.geometry)
    with pytest.raises(InputError, match=r"lens.save\(folder\)"):
        fresh.simulate(FEW)
    with pytest.raises(InputError, match=r"lens.save\(folder\)"):
        fresh.report()
    with pytest.raises(InputError, match="LensDesign"):
        Lens("design", small_lens.geometry)


def test_trace_takes_a_lens_as_it_takes_its_pixel_grid(small_lens):
    p = SimulationParameters(photons=5_000, seed=1, batch_size=5_000)
    a = trace(small_lens, p)
    b = trace(TraceLens.from_design(small_lens.design, small_lens.geometry), p)
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.label_moments, b.label_moments)
    assert a.emitted == 5_000


def test_one_reader_for_every_command(demo_folder, tmp_path):
    f = read_lens_folder(demo_folder)
    assert f.geometry is not None and f.design.shape[1] == 12
    assert read_lens_folder(demo_folder, geometry="skip").geometry is None
    with pytest.raises(InputError, match="does not exist"):
        Lens.load(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    for fn in (Lens.load, api.simulate, api.report, api.refine):
        with pytest.raises(InputError, match="holds no lens.json"):
            fn(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "lens.json").write_text("{")
    with pytest.raises(InputError, match="not valid JSON"):
        Lens.load(tmp_path / "bad")
