"""lens.json: schema, determinism, exact round trip, and the rays of the file's prisms."""

import json
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from anaglyph_caustics import design as dz
from anaglyph_caustics import optics
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.exchange import lens_json as lj
from anaglyph_caustics.parameters import DesignParameters, Setup


@dataclass(frozen=True)
class FakeTargets:
    intensity: np.ndarray
    disparity: np.ndarray
    parallax: np.ndarray
    scale: dict = field(default_factory=dict)


@pytest.fixture(scope="module")
def lens():
    params = DesignParameters(
        setup=Setup(screen_distance=0.15, pixel_size=0.8e-3), overall_intensity=1.8
    )
    n_c, n_r, _ = params.indices
    rng = np.random.default_rng(1)
    H, W = 9, 30
    inten = rng.uniform(0.2, 1, (H, W))
    inten[rng.uniform(size=(H, W)) < 0.15] = 0
    d_max = optics.disparity(params.max_angle, n_c, n_r, 0.15)
    D = np.clip(np.cumsum(rng.normal(0, 0.3, (H, W)), axis=1), -1, 1) * d_max * 0.9
    P = D / d_max * optics.parallax_motion(params.max_angle, n_c, n_r)
    des = dz.design_from_targets(
        FakeTargets(inten, D, P, {"mapping": "test", "rescaled": False}), params
    )
    assert des.history.overlaps[0] > 0
    return des


def _refract_x(alpha, n):
    """Sideways slope dx/d(-z) of a vertical ray leaving a facet tilted by alpha (Snell)."""
    d = np.array([0.0, 0.0, -1.0])
    normal = np.array([-math.sin(alpha), 0.0, -math.cos(alpha)])
    cos_i = d @ normal
    k = 1 - n**2 * (1 - cos_i**2)
    t = n * d + (math.sqrt(k) - n * cos_i) * normal
    return t[0] / -t[2]


def test_round_trip_is_exact(lens, tmp_path):
    p = lj.write_lens_json(tmp_path / "lens.json", lens)
    back = lj.design_from_dict(lj.read_lens_json(p))
    for name in (
        "pixel_x",
        "pixel_y",
        "target_intensity",
        "target_disparity",
        "target_parallax",
        "active",
        "alpha",
        "prism_x",
        "prism_width",
        "designed_intensity",
        "designed_disparity",
        "designed_parallax",
        "intensity_error",
        "disparity_error",
        "initial_prism_x",
        "initial_prism_width",
        "initial_alpha",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(lens, name), err_msg=name)
    for name in ("overlaps", "intensity_error_mean", "disparity_error_mean", "rows_iterations"):
        np.testing.assert_array_equal(getattr(back.history, name), getattr(lens.history, name))
    assert back.history.forced_rows == lens.history.forced_rows
    assert back.params.to_dict() == lens.params.to_dict()
    assert (back.n_cyan, back.n_red, back.n_mean) == (lens.n_cyan, lens.n_red, lens.n_mean)
    assert back.disparity_scale == lens.disparity_scale
    # and writing the read design again gives the same bytes, lens.json and its sidecar
    (tmp_path / "again").mkdir()
    p2 = lj.write_lens_json(tmp_path / "again" / "lens.json", back)
    assert p2.read_bytes() == p.read_bytes()
    assert lj.sidecar_path(p2).read_bytes() == lj.sidecar_path(p).read_bytes()


@pytest.mark.parametrize("sidecar", [True, False])
def test_output_is_deterministic_and_valid_json(lens, tmp_path, sidecar):
    out = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        p = lj.write_lens_json(
            tmp_path / name / "lens.json", lens, extra={"source": "test"}, sidecar=sidecar
        )
        out.append((p.read_bytes(), lj.sidecar_path(p)))
    (a, side_a), (b, side_b) = out
    assert a == b
    assert side_a.is_file() == side_b.is_file() == sidecar
    if sidecar:
        assert side_a.read_bytes() == side_b.read_bytes()
    d = json.loads(a)  # strict JSON: no NaN literals
    assert b"NaN" not in a and b"Infinity" not in a
    assert d["source"] == "test"
    assert ("sidecar" in d) == sidecar
    # inactive pixels: null angle and position in the JSON, NaN in the sidecar
    px = lj.read_lens_json(tmp_path / "a" / "lens.json")["pixels"]
    inactive = [k for k, v in enumerate(px["active"]) if not v]
    assert inactive
    for k in inactive:
        for key in ("alpha", "prism_x"):
            v = px[key][k]
            assert (np.isnan(v) if sidecar else v is None), key
    assert all(px["prism_width"][k] == 0.0 for k in inactive)


def test_a_reused_sidecar_gives_the_bytes_of_one_write(lens, tmp_path):
    """The demo writes lens.json twice (before and after the fabrication files): the
    second write keeps the sidecar and must give the bytes a single write gives."""
    for name in ("once", "twice"):
        (tmp_path / name).mkdir()
    once = lj.write_lens_json(tmp_path / "once" / "lens.json", lens,
                              extra={"fabrication": {"files": {"lens.stl": 84}}})
    twice = tmp_path / "twice" / "lens.json"
    lj.write_lens_json(twice, lens, extra={"fabrication": None})
    side = lj.sidecar_path(twice)
    side_mtime = side.stat().st_mtime_ns
    lj.write_lens_json(twice, lens, extra={"fabrication": {"files": {"lens.stl": 84}}},
                       reuse_sidecar=True)
    assert twice.read_bytes() == once.read_bytes()
    assert side.read_bytes() == lj.sidecar_path(once).read_bytes()
    assert side.stat().st_mtime_ns == side_mtime  # kept, not written again
    # a sidecar of other arrays is not reused: it is written anew
    lj.write_lens_json(twice, lens, extra={"fabrication": None,
                                           "big": np.arange(100.0)})
    lj.write_lens_json(twice, lens, extra={"fabrication": {"files": {"lens.stl": 84}}},
                       reuse_sidecar=True)
    assert twice.read_bytes() == once.read_bytes()
    assert side.read_bytes() == lj.sidecar_path(once).read_bytes()
    back = lj.read_lens_json(twice)
    assert np.array_equal(back["pixels"]["alpha"], lj.read_lens_json(once)["pixels"]["alpha"],
                          equal_nan=True)


def test_sidecar_holds_every_large_array_and_nothing_else(lens, tmp_path):
    p = lj.write_lens_json(tmp_path / "lens.json", lens)
    d = json.loads(p.read_text())
    H, W = lens.shape
    assert d["format"]["version"] == 2
    assert d["pixels"]["alpha"] == {"sidecar_array": "pixels/alpha", "dtype": "<f8",
                                    "shape": [H * W]}
    assert d["pixels"]["active"]["dtype"] == "|b1"
    with np.load(lj.sidecar_path(p)) as z:
        names = set(z.files)
        assert d["sidecar"]["arrays"] == len(names)
        np.testing.assert_array_equal(z["pixels/alpha"], lens.alpha.ravel())
    assert {f"pixels/{c}" for c in lj.PIXEL_COLUMNS} <= names
    # short lists stay in the JSON
    assert isinstance(d["relaxation_history"]["overlapping_pairs"], list)
    assert d["setup"]["light_direction"] == [0.0, 0.0, -1.0]


def test_split_arrays_is_generic_and_join_inverts_it():
    doc = {
        "a": {"rows": [{"x": np.arange(100.0), "k": list(range(70)), "short": [1, 2]}]},
        "flags": [True] * 65,
        "holes": [1.5] * 64 + [None],
        "names": ["x"] * 100,
    }
    out, arrays = lj.split_arrays(doc)
    assert set(arrays) == {"a/rows/0/x", "a/rows/0/k", "flags", "holes"}
    assert arrays["a/rows/0/k"].dtype == np.int64 and arrays["flags"].dtype == bool
    assert np.isnan(arrays["holes"][-1]) and out["names"] == doc["names"]
    assert out["a"]["rows"][0]["short"] == [1, 2]
    back = lj.join_arrays(json.loads(json.dumps(out)), arrays)
    np.testing.assert_array_equal(back["a"]["rows"][0]["x"], doc["a"]["rows"][0]["x"])
    np.testing.assert_array_equal(back["a"]["rows"][0]["k"], np.arange(70))
    with pytest.raises(InputError, match="lacks the array"):
        lj.join_arrays(out, {})


def test_missing_or_foreign_sidecar_is_a_clear_error(lens, tmp_path):
    p = lj.write_lens_json(tmp_path / "lens.json", lens)
    side = lj.sidecar_path(p)
    data = side.read_bytes()
    side.write_bytes(data + b"\0")
    with pytest.raises(InputError, match="belongs to another design"):
        lj.read_lens_json(p)
    side.unlink()
    with pytest.raises(InputError, match="copy lens.json together with its sidecar"):
        lj.read_lens_json(p)


def test_schema_has_everything_a_renderer_needs(lens, tmp_path):
    d = lj.read_lens_json(lj.write_lens_json(tmp_path / "lens.json", lens))
    for key in (
        "format",
        "package",
        "units",
        "parameters",
        "material",
        "wavelengths",
        "indices",
        "setup",
        "disparity_mapping",
        "statistics",
        "relaxation_history",
        "pixels",
    ):
        assert key in d
    assert d["format"] == {
        "name": lj.FORMAT_NAME,
        "version": lj.FORMAT_VERSION,
        "schema": "docs/lens-json.md",
    }
    assert d["units"]["length"] == "metres" and d["units"]["angle"] == "radians"
    assert d["material"]["sellmeier_B"] == list(lens.params.material.sellmeier_b)
    s = d["setup"]
    assert s["light_direction"] == [0.0, 0.0, -1.0] and s["screen_plane_z_m"] == 0.0
    assert s["prism_lowest_point_z_m"] == 0.15 and s["image_shape"] == [9, 30]
    H, W = lens.shape
    for name in lj.PIXEL_COLUMNS:
        assert len(d["pixels"][name]) == H * W, name
    assert d["pixels"]["row"][W + 3] == 1 and d["pixels"]["col"][W + 3] == 3
    assert d["pixels"]["x"][W + 3] == lens.pixel_x[3] and d["pixels"]["y"][W + 3] == lens.pixel_y[1]
    assert set(d["pixel_units"]) == set(lj.PIXEL_COLUMNS)
    assert d["disparity_mapping"]["mapping"] == "test"


def test_statistics_match_the_pixel_columns(lens, tmp_path):
    d = lj.read_lens_json(lj.write_lens_json(tmp_path / "lens.json", lens))
    px = d["pixels"]
    act = np.array(px["active"])
    for key, col in (
        ("intensity_error_abs", "intensity_error"),
        ("disparity_error_abs", "disparity_error"),
    ):
        e = np.abs(np.array(px[col], dtype=float)[act])
        st = d["statistics"][key]
        assert st["mean"] == pytest.approx(e.mean(), rel=1e-12)
        assert st["max"] == e.max()
        assert st["p95"] == pytest.approx(np.sort(e)[int(np.ceil(0.95 * e.size)) - 1], rel=0.2)
        assert st["mean"] <= st["p95"] <= st["max"]
    assert d["statistics"]["active_pixels"] == act.sum()
    assert d["statistics"]["final_overlapping_pairs"] == 0
    assert (
        d["relaxation_history"]["overlapping_pairs"][0]
        == d["statistics"]["initial_overlapping_pairs"]
    )


def test_each_prism_in_the_file_lights_its_own_pixel_with_its_disparity(lens, tmp_path):
    """Only the files' numbers and Snell's law: no call into the package.

    The reader a user would write: json for lens.json, numpy for its sidecar.
    """
    p = lj.write_lens_json(tmp_path / "lens.json", lens)
    d = json.loads(p.read_text())
    side = np.load(tmp_path / d["sidecar"]["file"])
    n_c, n_r = d["indices"]["cyan"], d["indices"]["red"]
    z_h = d["setup"]["prism_lowest_point_z_m"]
    px = {k: side[v["sidecar_array"]] for k, v in d["pixels"].items()}
    checked = 0
    for k, active in enumerate(px["active"]):
        if not active:
            continue
        a, x, w = px["alpha"][k], px["prism_x"][k], px["prism_width"][k]
        z_c = z_h + 0.5 * w * math.tan(abs(a))
        assert px["facet_centre_z"][k] == pytest.approx(z_c, rel=1e-15)
        x_red = x + z_c * _refract_x(a, n_r)
        x_cyan = x + z_c * _refract_x(a, n_c)
        assert abs(0.5 * (x_red + x_cyan) - px["x"][k]) < 1e-9
        assert abs((x_cyan - x_red) - px["designed_disparity"][k]) < 1e-9
        checked += 1
    assert checked == int(lens.active.sum())


def test_extra_keys_must_not_clash(lens, tmp_path):
    with pytest.raises(InputError, match="clash"):
        lj.write_lens_json(tmp_path / "x.json", lens, extra={"pixels": 1})
    assert not (tmp_path / "x.json").exists()


def test_geometry_section(lens, tmp_path):
    from anaglyph_caustics import geometry

    geom = geometry.build_geometry(lens, geometry.GeometryParameters())
    d = lj.read_lens_json(lj.write_lens_json(tmp_path / "lens.json", lens, geom))
    want = json.loads(lj.dumps(geometry.geometry_to_dict(geom)))

    def same(a, b, path="geometry"):
        if isinstance(b, dict):
            assert isinstance(a, dict) and a.keys() == b.keys(), path
            for k in b:
                same(a[k], b[k], f"{path}/{k}")
        elif isinstance(a, np.ndarray):  # from the sidecar: NaN where the JSON has null
            ref = np.array([np.nan if v is None else v for v in b], dtype=a.dtype)
            np.testing.assert_array_equal(a, ref, err_msg=path)
        elif isinstance(b, list):
            assert len(a) == len(b), path
            for k, (x, y) in enumerate(zip(a, b, strict=True)):
                same(x, y, f"{path}/{k}")
        else:
            assert a == b, path

    same(d["geometry"], want)
    assert geometry.geometry_from_dict(d["geometry"]).rows[3].vertices.tolist() == (
        geom.rows[3].vertices.tolist())


@pytest.mark.parametrize("suffix", [".json", ".csv"])
def test_history_file(lens, tmp_path, suffix):
    p = lj.write_history(lens, tmp_path / f"history{suffix}")
    h = lens.history
    if suffix == ".json":
        d = json.loads(p.read_text())
        assert d["overlapping_pairs"] == h.overlaps.tolist()
        assert d["mean_abs_intensity_error"] == h.intensity_error_mean.tolist()
        assert d["forced_rows"] == h.forced_rows
        assert len(d["rows_iterations"]) == lens.shape[0]
    else:
        lines = p.read_text().splitlines()
        assert (
            lines[0]
            == "iteration,overlapping_pairs,mean_abs_intensity_error,mean_abs_disparity_error"
        )
        assert len(lines) == len(h.overlaps) + 1
        last = lines[-1].split(",")
        assert int(last[1]) == h.overlaps[-1] and float(last[2]) == h.intensity_error_mean[-1]


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        lj.read_lens_json(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        lj.read_lens_json(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text('{"format": {"name": "something else"}}')
    with pytest.raises(InputError, match="not an anaglyph-caustics lens.json"):
        lj.read_lens_json(tmp_path / "other.json")
    with pytest.raises(InputError, match="lacks the key"):
        lj.design_from_dict({"format": {"name": lj.FORMAT_NAME}})
    with pytest.raises(InputError, match="LensDesign"):
        lj.lens_dict({"not": "a design"})


def test_missing_output_folder_is_refused(lens, tmp_path):
    for write in (lj.write_lens_json, lj.write_history, preview.write_preview):
        with pytest.raises(InputError, match="does not exist; create it"):
            if write is lj.write_lens_json:
                write(tmp_path / "no" / "lens.json", lens)
            else:
                write(lens, tmp_path / "no" / "file.json")


# ------------------------------------------------- the ideal caustic and preview.png
# (caustic.ideal_caustic is what preview.png shows; its tests are kept beside the writer's)

from anaglyph_caustics import caustic  # noqa: E402
from anaglyph_caustics.exchange import preview  # noqa: E402


def test_ideal_caustic_places_red_and_cyan_light_where_snell_says(lens):
    s = 5
    im = caustic.ideal_caustic(lens, supersample=s)
    H, W = lens.shape
    assert im["red"].shape == im["cyan"].shape == im["target"].shape == (H * s, W * s)
    assert im["anaglyph"].shape == (H * s, W * s, 3)
    np.testing.assert_array_equal(im["anaglyph"][..., 0], np.clip(im["red"], 0, 1))
    np.testing.assert_array_equal(im["anaglyph"][..., 1], np.clip(im["cyan"], 0, 1))
    np.testing.assert_array_equal(im["anaglyph"][..., 2], np.clip(im["cyan"], 0, 1))
    # energy: each prism's designed intensity over one pixel's area (light landing
    # outside the image is dropped)
    p_s = lens.params.setup.pixel_size
    h = lens.params.setup.pixel_height
    cell_area = (p_s / s) * (h / s)
    x_red, x_cyan = caustic.landing_positions(lens)
    inside = lens.active & (np.abs(x_red) < W * p_s / 2 - p_s / 2)
    expect = lens.designed_intensity[inside].sum() * p_s * h
    assert im["red"].sum() * cell_area <= lens.designed_intensity.sum() * p_s * h * (1 + 1e-12)
    assert im["red"].sum() * cell_area >= expect * (1 - 1e-12)
    # the light of the red/cyan centre rays, traced by Snell's law from the file's numbers
    z_h = lens.screen_distance
    for r, c in zip(*np.nonzero(lens.active), strict=True):
        a, x, w = lens.alpha[r, c], lens.prism_x[r, c], lens.prism_width[r, c]
        z_c = z_h + 0.5 * w * math.tan(abs(a))
        assert x_red[r, c] == pytest.approx(x + z_c * _refract_x(a, lens.n_red), abs=1e-12)
        assert x_cyan[r, c] == pytest.approx(x + z_c * _refract_x(a, lens.n_cyan), abs=1e-12)


def test_single_prism_spot_is_centred_on_its_ray():
    params = DesignParameters(setup=Setup(screen_distance=0.2, pixel_size=1e-3))
    H, W = 2, 21
    inten = np.zeros((H, W))
    inten[0, 10] = 0.7
    inten[1, 4] = 0.4
    D = np.zeros((H, W))
    D[0, 10] = 2.5e-3
    D[1, 4] = -1.7e-3
    des = dz.design_from_targets(FakeTargets(inten, D, np.zeros_like(D)), params)
    s = 8
    im = caustic.ideal_caustic(des, supersample=s)
    xs = (np.arange(W * s) + 0.5) * (1e-3 / s) - W * 1e-3 / 2
    for r, c in ((0, 10), (1, 4)):
        for view, sign in (("red", -1), ("cyan", 1)):
            row = im[view][r * s]
            centroid = (row * xs).sum() / row.sum()
            assert centroid == pytest.approx(des.pixel_x[c] + sign * D[r, c] / 2, abs=1e-12)
            assert row.max() == pytest.approx(des.designed_intensity[r, c], rel=1e-12)
            assert row.sum() / s == pytest.approx(des.designed_intensity[r, c], rel=1e-12)


def test_preview_png_is_deterministic(lens, tmp_path):
    import imageio.v3 as iio

    a = preview.write_preview(lens, tmp_path / "a.png").read_bytes()
    b = preview.write_preview(lens, tmp_path / "b.png").read_bytes()
    assert a == b
    img = iio.imread(tmp_path / "a.png")
    assert img.ndim == 3 and img.shape[1] > img.shape[0]


def _design_of_shape(H, W):
    params = DesignParameters(setup=Setup(screen_distance=0.2, pixel_size=1e-3))
    rng = np.random.default_rng(2)
    inten = rng.uniform(0.2, 1, (H, W))
    D = rng.uniform(-3e-3, 3e-3, (H, W))
    return dz.design_from_targets(FakeTargets(inten, D, np.zeros_like(D)), params)


@pytest.mark.parametrize("shape", [None, (2, 21), (40, 9)])
def test_preview_keeps_every_text_inside_and_clear_of_the_others(lens, shape):
    design = lens if shape is None else _design_of_shape(*shape)
    fig = preview.preview_figure(design)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    w, h = fig.canvas.get_width_height()
    texts = [("label", t) for t in fig.texts]
    for ax in fig.axes:
        texts += [("label", t) for t in (ax.title, ax.xaxis.label, ax.yaxis.label)]
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            texts += [(axis, t.label1) for t in axis.get_major_ticks()
                      if lo - 1e-9 <= t.get_loc() <= hi + 1e-9 and t.label1.get_visible()]
    boxes = [(k, t.get_text(), t.get_window_extent(renderer)) for k, t in texts
             if t.get_visible() and t.get_text()]
    assert sum(k == "label" for k, _, _ in boxes) == 1 + 5 * 3  # the summary, the panels
    for _, text, bb in boxes:
        assert bb.x0 >= -0.5 and bb.y0 >= -0.5 and bb.x1 <= w + 0.5 and bb.y1 <= h + 0.5, text
    for i, (k1, s1, b1) in enumerate(boxes):
        for k2, s2, b2 in boxes[i + 1:]:
            if "label" in (k1, k2) or k1 is k2:
                overlap = min(min(b1.x1, b2.x1) - max(b1.x0, b2.x0),
                              min(b1.y1, b2.y1) - max(b1.y0, b2.y0))
                assert overlap <= 0.5, (s1, s2)


def test_preview_refuses_bad_input(lens):
    with pytest.raises(InputError, match="supersample"):
        caustic.ideal_caustic(lens, supersample=0)
    with pytest.raises(InputError, match="LensDesign"):
        caustic.ideal_caustic({"red": 1})


def test_dumps_writes_strict_json_with_null_for_non_finite_numbers():
    obj = {
        "long": [1.5, float("nan"), -float("inf"), float("inf"), 0.1] * 10,
        "short": [float("nan"), 2, True, None],
        "text": ["NaN is a word", float("nan")] * 12,
        "nested": [{"a": float("nan"), "b": [1, 2]}] * 20,
        "np": np.array([np.nan, 1.0, 1e-300]),
        "scalars": {"i": np.int64(3), "b": np.bool_(True), "f": np.float64(0.1)},
    }
    text = lj.dumps(obj)
    assert "NaN" not in text.replace("NaN is a word", "") and "Infinity" not in text
    back = json.loads(text)
    assert back["long"][:5] == [1.5, None, None, None, 0.1]
    assert back["short"] == [None, 2, True, None]
    assert back["text"][:2] == ["NaN is a word", None]
    assert back["nested"][0] == {"a": None, "b": [1, 2]}
    assert back["np"] == [None, 1.0, 1e-300]
    assert back["scalars"] == {"i": 3, "b": True, "f": 0.1}
    # floats round-trip exactly
    vals = np.random.default_rng(0).normal(size=200) * 10.0 ** np.arange(-100, 100)
    assert json.loads(lj.dumps({"v": vals}))["v"] == vals.tolist()


def test_preview_shows_light_through_the_srgb_transfer_function():
    from anaglyph_caustics.exchange.preview import _srgb_encode

    x = np.array([0.0, 0.002, 0.0031308, 0.18, 0.5, 1.0, 1.5, np.nan])
    y = _srgb_encode(x)
    # IEC 61966-2-1 values, independently: 18 % grey → 0.4614, 50 % → 0.7354
    np.testing.assert_allclose(y[[0, 5, 6, 7]], [0.0, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(y[1], 12.92 * 0.002)
    np.testing.assert_allclose(y[3], 0.46135612950044164, rtol=1e-12)
    np.testing.assert_allclose(y[4], 0.7353569830524495, rtol=1e-12)
    assert np.all(np.diff(y[:6]) > 0)
