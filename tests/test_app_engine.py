"""The browser app's engine (``app/engine.py``) and ``serve`` command, without a browser."""

import math
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from anaglyph_caustics.app import engine
from anaglyph_caustics.cli import main
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.geometry import GeometryParameters
from anaglyph_caustics.materials import get_material
from anaglyph_caustics.parameters import DesignParameters, Setup

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    s = engine.Session(tmp_path_factory.mktemp("app"))
    s.set_example("circle", 24)
    s.update({"caustic_width_mm": 48.0})
    yield s
    s.close()


def test_form_values_become_si_parameters():
    dp, gp = engine.parameters_from_form(
        {"screen_distance_mm": 250, "caustic_width_mm": 120, "overall_intensity": 1.5,
         "error_balance": 0.8, "max_angle_deg": 30, "material": "polycarbonate",
         "profile": "planar", "alignment": "thick"}, 60)
    assert dp.setup.screen_distance == pytest.approx(0.25)
    assert dp.setup.pixel_size == pytest.approx(0.12 / 60)
    assert dp.max_angle == pytest.approx(math.radians(30))
    assert (dp.overall_intensity, dp.error_balance) == (1.5, 0.8)
    assert dp.material.name == get_material("polycarbonate").name
    assert (gp.profile, gp.alignment) == ("planar", "thick")


def test_the_page_defaults_are_the_libraries_defaults():
    dp, gp = engine.parameters_from_form({}, 100)
    ref = DesignParameters()
    assert dp.overall_intensity == ref.overall_intensity
    assert dp.error_balance == ref.error_balance
    assert dp.max_angle == pytest.approx(ref.max_angle)
    assert dp.setup.screen_distance == Setup().screen_distance
    # an example's caustic is as wide as the screen distance, as on the command line
    assert dp.setup.pixel_size * 100 == pytest.approx(Setup().screen_distance)
    assert (gp.profile, gp.alignment) == (GeometryParameters().profile,
                                         GeometryParameters().alignment)
    spec = {p["name"]: p for p in engine.parameter_spec()}
    assert spec["overall_intensity"]["default"] == ref.overall_intensity
    # the hover texts are the command line's own help
    assert "Eq. 7" in spec["overall_intensity"]["help"]
    assert "critical angle" in spec["max_angle_deg"]["help"]
    assert all(p["help"] for p in spec.values())


@pytest.mark.parametrize("form, word", [
    ({"overall_intensity": 40}, "overall intensity must lie between"),
    ({"screen_distance_mm": "far"}, "must be a number"),
    ({"max_angle_deg": float("nan")}, "must lie between"),
    ({"profile": "round"}, "profile must be one of"),
])
def test_bad_form_values_are_input_errors(form, word):
    with pytest.raises(InputError, match=word):
        engine.parameters_from_form(form, 50)


def test_trace_batches_add_up():
    t = engine.TraceSettings(photons=1_234_567, first_batch=100_000, max_batch=300_000)
    b = t.batches()
    assert sum(b) == 1_234_567
    assert b[0] == 100_000 and max(b) == 300_000 and b[1] == 200_000


def test_combined_batches_are_one_trace_of_all_their_photons(session):
    """Two batches of other seeds, combined, against one run of as many photons."""
    from anaglyph_caustics.simulation import SimulationParameters
    from anaglyph_caustics.simulation.tracer import TraceLens, trace

    des, geom = session.design, session.geometry()

    z = des.screen_distance * np.array([0.9, 1.0, 1.1])

    def run(n, seed):
        return trace(TraceLens.from_design(des, geom),
                     SimulationParameters(photons=n, seed=seed, screen_distances=tuple(z)))

    a, b = run(30_000, 1), run(50_000, 2)
    c = engine._combine(a, b)
    one = run(80_000, 9)
    assert c.emitted == 80_000
    assert c.to_screen_direct == a.to_screen_direct + b.to_screen_direct
    # W per photon of one run of 80 000 photons: irradiance · area / N
    assert c.energy_per_photon == pytest.approx(one.irradiance * one.top_area / 80_000)
    # the energy that reached the screen: the same within the photon noise (~1 %)
    e_c, e_one = c.images[..., 0].sum(), one.images[..., 0].sum()
    assert e_c == pytest.approx(e_one, rel=0.05)
    from anaglyph_caustics.simulation.run import analyse

    _, _, m = analyse(c, des, geom)  # the measurement reads the combination as one run
    assert m["light_throughput"] == (a.to_screen + b.to_screen) / 80_000
    _, _, m1 = analyse(one, des, geom)
    assert m["intensity_correlation"] == pytest.approx(m1["intensity_correlation"], abs=0.05)


def test_parallax_moves_the_prisms_light_by_the_prism_formula(session):
    """Lens raised by Δz: each ray lands sign(α) Δz tan(β − |α|) farther (Eqs. 1-4)."""
    import dataclasses

    from anaglyph_caustics import caustic

    des = session.design
    x0, _ = caustic.landing_positions(des)
    z_h = des.screen_distance
    sp = des.params.setup
    moved = dataclasses.replace(des, params=des.params.replace(
        setup=Setup(z_h + 0.03, sp.pixel_size, sp.row_height)))
    x1, _ = caustic.landing_positions(moved)
    a = np.abs(des.alpha)
    beta = np.arcsin(des.n_red * np.sin(a))
    expect = np.sign(des.alpha) * 0.03 * np.tan(beta - a)
    ok = np.asarray(des.active, bool)
    np.testing.assert_allclose((x1 - x0)[ok], expect[ok], rtol=1e-9, atol=1e-15)
    assert session.parallax(z_h * 1e3 + 30.0)["anaglyph"].startswith("data:image/png")
    with pytest.raises(InputError):
        session.parallax("near")


def test_lens3d_carries_the_outlines_and_the_fabrication_figures(session):
    import json

    from anaglyph_caustics.exchange.layout import layout_rows
    from anaglyph_caustics.exchange.mesh import expected_volume

    data = session.lens3d()
    n = int.from_bytes(data[:4], "little")
    h = json.loads(data[4:4 + n])
    xz = np.frombuffer(data[4 + n:], dtype="<f4").reshape(-1, 2)
    g = session.geometry()
    assert len(h["rows"]) == len(g.rows) == h["row_count"]
    assert xz.shape[0] == sum(len(r.vertices) for r in g.rows)
    r0 = g.rows[0]
    v = np.asarray(r0.vertices)
    np.testing.assert_allclose(np.ptp(xz[:len(v), 0]), np.ptp(v[:, 0]) * 1e3, rtol=1e-5)
    assert h["volume_cm3"] == pytest.approx(expected_volume(g) * 1e6)
    assert h["mass_g"] == pytest.approx(expected_volume(g) * 1180.0 * 1e3)
    assert h["sheets"] == layout_rows(g).n_sheets
    assert xz[:, 1].min() == pytest.approx(0.0, abs=1e-6)


def test_uploads_are_bounded_and_named_by_the_users_file(tmp_path):
    s = engine.Session(tmp_path)
    try:
        with pytest.raises(InputError, match="must be one of"):
            s.save_upload("intensity", "photo.jpg", b"...")
        with pytest.raises(InputError, match="empty"):
            s.save_upload("cue", "d.png", b"")
        with pytest.raises(InputError, match="larger than"):
            s.save_upload("cue", "d.npy", b"0" * (engine.MAX_UPLOAD_BYTES + 1))
        with pytest.raises(InputError, match="unknown upload"):
            s.save_upload("../../etc", "x.png", b"1")
        with pytest.raises(InputError, match="upload the intensity"):
            s.set_uploaded()
        s.save_upload("intensity", "../../my photo.png", b"not a png")
        assert sorted(p.name for p in s.folder.iterdir()) == ["upload-intensity.png"]
        buf = tmp_path / "d.npy"
        np.save(buf, np.zeros((4, 4)))
        s.save_upload("cue", "depth.npy", buf.read_bytes())
        with pytest.raises(InputError) as e:
            s.set_uploaded("disparity")
        assert "my photo.png" in str(e.value) and str(s.folder) not in str(e.value)
        with pytest.raises(InputError, match="disparity, depth or parallax"):
            s.set_uploaded("heights")
    finally:
        s.close()
    assert not s.folder.exists()


def test_too_many_pixels_are_refused_from_the_header(tmp_path):
    s = engine.Session(tmp_path)
    try:
        big = tmp_path / "big.npy"
        np.save(big, np.zeros((500, 400), dtype=np.float32))
        s.save_upload("intensity", "big.npy", big.read_bytes())
        s.save_upload("cue", "big.npy", big.read_bytes())
        with pytest.raises(InputError, match="resize it"):
            s.set_uploaded()
        with pytest.raises(InputError, match="width"):
            s.set_example("circle", 4000)
    finally:
        s.close()


def test_serve_help_and_a_busy_port(capsys):
    import tempfile

    before = set(Path(tempfile.gettempdir()).glob("anaglyph-app-*"))
    with pytest.raises(SystemExit):
        from anaglyph_caustics.cli import build_parser

        build_parser().parse_args(["serve", "--help"])
    assert "127.0.0.1" in capsys.readouterr().out
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["serve", "--port", str(port)]) == 2
    assert "cannot listen on 127.0.0.1" in capsys.readouterr().err
    assert set(Path(tempfile.gettempdir()).glob("anaglyph-app-*")) <= before  # none left


def test_the_command_line_does_not_import_the_web_framework():
    code = ("import sys, anaglyph_caustics.cli as c; c.build_parser(); "
            "print(any(m.split('.')[0] in ('starlette', 'uvicorn') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True)
    assert out.stdout.strip() == "False"


def test_a_fabrication_process_takes_the_command_lines_constrained_path(tmp_path):
    s = engine.Session(tmp_path)
    try:
        s.set_example("circle", 40)
        s.update({"caustic_width_mm": 120.0, "process": "laser"})
        des = s.design
        # rows of the laser's 4 mm sheet: the 120 mm caustic has 30 of them
        assert des.params.setup.pixel_height == pytest.approx(4e-3)
        assert des.shape == (30, 40)
        assert des.prism_width[des.active].min() >= 0.15e-3
        g = s.geometry()
        assert g.reports["smallest_segment_m"] >= 1e-6
        assert g.parameters["min_tooth_m"] == pytest.approx(4 * 0.15e-3)
        # the download is the command line's lens of the same process
        import json
        import zipfile

        with zipfile.ZipFile(s.lens_zip()) as zf:
            name = next(n for n in zf.namelist() if n.endswith("/run.json"))
            run = json.loads(zf.read(name))
        assert run["parameters"]["process"]["name"] == "laser"
        # back to no process: the ideal lens with square pixels
        s.update({"caustic_width_mm": 120.0, "process": "none"})
        assert s.design.params.setup.pixel_height == pytest.approx(3e-3)
    finally:
        s.close()


def test_a_stereo_pair_upload_designs_from_the_left_view(tmp_path):
    import imageio.v3 as iio
    from skimage import data, transform

    left, right, _ = data.stereo_motorcycle()
    shape = (left.shape[0] // 4, left.shape[1] // 4)  # a small pair: quick to match
    views = [(transform.resize(v, shape, anti_aliasing=True) * 255).astype(np.uint8)
             for v in (left, right)]
    s = engine.Session(tmp_path)
    try:
        for role, v in zip(("left", "right"), views, strict=True):
            p = tmp_path / f"{role}.png"
            iio.imwrite(p, v)
            s.save_upload(role, f"my-{role}.png", p.read_bytes())
        with pytest.raises(InputError, match="must be one of"):
            s.save_upload("left", "pair.pfm", b"PF\n1 1\n-1\n")
        inp = s.set_stereo(60)
        assert inp["width"] == 60 and inp["source"]["stereo"] == ["my-left.png", "my-right.png"]
        assert inp["cue_kind"] == "disparity"
        # the motorcycle's disparity is positive where it is nearer; the map has a range
        lo, hi = inp["cue_range"]
        assert hi > lo
        pv = s.update({"caustic_width_mm": 60.0})
        assert s.design.shape[1] == 60 and "anaglyph" in pv["images"]
    finally:
        s.close()


def test_a_stereo_pair_needs_both_views(tmp_path):
    s = engine.Session(tmp_path)
    try:
        with pytest.raises(InputError, match="upload the left and the right view first"):
            s.set_stereo(60)
    finally:
        s.close()
