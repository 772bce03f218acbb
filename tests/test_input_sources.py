"""Every input source through the command line: design → simulate → report, and bad input.

The sources are two image files, a built-in example, a stereo photo pair (``--stereo``) and a
3-D model (``--scene``); :func:`anaglyph_caustics.inputs.resolve_inputs` is their one entry.
"""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest
from skimage import data

from anaglyph_caustics import cli, inputs
from anaglyph_caustics.errors import InputError


def _run(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _error(argv, capsys, match, out_dir):
    rc, out, err = _run([*argv, "-o", out_dir, "-q"], capsys)
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("anaglyph-caustics: error: "), err
    assert match in lines[0], lines[0]
    assert not out_dir.exists()
    return lines[0]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    left, right, _ = data.stereo_motorcycle()
    iio.imwrite(d / "left.png", left)
    iio.imwrite(d / "right.jpg", right, quality=95)  # phones write JPEG
    return d / "left.png", d / "right.jpg"


def _end_to_end(tmp_path, capsys, source_args, report_text):
    lens = tmp_path / "lens"
    rc, _, err = _run(["design", *source_args, "--width", "48", "--formats", "none", "-o", lens,
                       "-q"], capsys)
    assert rc == 0, err
    rc, _, err = _run(["simulate", lens, "--photons", "200000", "--screens", "190:210:3", "-q"],
                      capsys)
    assert rc == 0, err
    rc, _, err = _run(["report", lens, "-q"], capsys)
    assert rc == 0, err
    html = (lens / "report.html").read_text()
    assert report_text in html
    assert "Depth mappings" in html
    run = json.loads((lens / "run.json").read_text())
    metrics = json.loads((lens / "simulation" / "metrics.json").read_text())
    return lens, run, metrics


def test_stereo_end_to_end(tmp_path, capsys, pair):
    lens, run, _ = _end_to_end(tmp_path, capsys, ["--stereo", *pair],
                               "Confidence of the estimated disparity")
    st = run["source"]["stereo"]
    assert st["left_file"].endswith("left.png") and st["consistent_fraction"] > 0.6
    assert run["cue_kind"] == "disparity"
    conf = np.load(lens / "inputs" / "stereo_confidence.npy")
    inten = np.load(lens / "inputs" / "intensity.npy")
    assert conf.shape == inten.shape == (32, 48)
    # the pixel size follows the example rule: the caustic as wide as the screen distance
    setup = run["parameters"]["design"]["setup"]
    assert setup["pixel_size_m"] == pytest.approx(setup["screen_distance_m"] / 48)


def test_scene_end_to_end(tmp_path, capsys):
    lens, run, _ = _end_to_end(
        tmp_path, capsys, ["--scene", "shapes", "--camera", "15,35,45", "--light-deg=-20,50",
                           "--depth-mapping", "compress", "--occlusion", "offset", "--texture",
                           "0.2"], "Rendered from the 3-D model")
    sc = run["source"]["scene"]
    assert sc["camera"]["azimuth"] == pytest.approx(np.radians(15))
    assert run["cue_kind"] == "depth"
    d = run["parameters"]["design"]
    assert (d["depth_mapping"], d["occlusion"], d["texture"]) == ("compress", "offset", 0.2)
    html = (lens / "report.html").read_text()
    assert "occlusion none" not in html or "with the occlusion offset" in html


def test_scene_model_file(tmp_path, capsys):
    from anaglyph_caustics.scene import builtin_scene

    model = tmp_path / "shapes.glb"
    builtin_scene().export(model)
    rc, _, err = _run(["design", "--scene", model, "--width", "32", "--formats", "none", "-o",
                       tmp_path / "lens", "-q"], capsys)
    assert rc == 0, err


def test_sweep_from_a_scene(tmp_path, capsys):
    rc, _, err = _run(["sweep", "--scene", "shapes", "--width", "32", "--intensities", "1",
                       "--error-balances", "0.9", "-o", tmp_path / "sw", "-q"], capsys)
    assert rc == 0, err
    assert (tmp_path / "sw" / "sweep.png").is_file()


# --------------------------------------------------------------------------- bad input


def test_bad_stereo_pairs(tmp_path, capsys, pair):
    left, right = pair
    small = tmp_path / "small.png"
    iio.imwrite(small, iio.imread(left)[:100, :120])
    _error(["design", "--stereo", left, small], capsys, "same size", tmp_path / "o")
    _error(["design", "--stereo", right, left], capsys, "swapped", tmp_path / "o")
    flat = tmp_path / "flat.png"
    iio.imwrite(flat, np.full((80, 100), 128, np.uint8))
    _error(["design", "--stereo", flat, flat], capsys, "too little texture", tmp_path / "o")
    shifted = tmp_path / "shifted.png"
    iio.imwrite(shifted, np.roll(iio.imread(right), 5, axis=0))
    _error(["design", "--stereo", left, shifted], capsys, "vertically misaligned",
           tmp_path / "o")
    _error(["design", "--stereo", left, tmp_path / "none.png"], capsys, "does not exist",
           tmp_path / "o")
    _error(["design", "--stereo", left, right, "--cue-kind", "depth"], capsys,
           "gives a disparity", tmp_path / "o")
    _error(["design", "--example", "circle", "--rectify"], capsys, "need --stereo",
           tmp_path / "o")


def test_bad_scenes(tmp_path, capsys):
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00" * 10)
    _error(["design", "--scene", junk], capsys, "holds no triangles", tmp_path / "o")
    _error(["design", "--scene", tmp_path / "m.blend"], capsys, "unknown extension",
           tmp_path / "o")
    _error(["design", "--scene", "shapes", "--camera", "1"], capsys, "AZ,EL", tmp_path / "o")
    _error(["design", "--example", "circle", "--camera", "0,30"], capsys, "need --scene",
           tmp_path / "o")
    _error(["design", "--scene", "shapes", "--example", "circle"], capsys, "only one input",
           tmp_path / "o")


def test_resolve_inputs_sources(tmp_path):
    with pytest.raises(InputError, match="give an intensity"):
        inputs.resolve_inputs()
    ex = inputs.resolve_inputs(example="planes", width=30)
    assert ex.cue_kind == "depth" and ex.intensity.shape == (20, 30)
    np.save(tmp_path / "i.npy", ex.intensity)
    np.save(tmp_path / "c.npy", ex.cue)
    files = inputs.resolve_inputs(tmp_path / "i.npy", tmp_path / "c.npy", cue_kind="depth")
    np.testing.assert_array_equal(files.intensity, ex.intensity)
    np.testing.assert_array_equal(files.cue, ex.cue)
    with pytest.raises(InputError, match="does not apply"):
        inputs.resolve_inputs(tmp_path / "i.npy", tmp_path / "c.npy", width=10)
    sc = inputs.resolve_inputs(scene="shapes", width=40)
    assert sc.cue_kind == "depth" and sc.intensity.shape == (30, 40)
    assert set(sc.maps) == {"scene_coverage"}


def test_example_shapes_with_the_background_layer_end_to_end(tmp_path, capsys):
    lens, run, metrics = _end_to_end(
        # 1 mm pixels: the depth edges' gaps are a few pixels wide (at 0.2 m / 48 px they
        # are under half a pixel, and the layer has nothing to fill)
        tmp_path, capsys, ["--example", "shapes", "--occlusion", "background",
                           "--pixel-size-mm", "1"],
        "without and with the background layer")
    d = run["parameters"]["design"]
    assert d["occlusion"] == "background" and run["source"]["example"] == "shapes"
    lj = json.loads((lens / "lens.json").read_text())
    # two lens rows of half the row height per image row (48 px wide: 36 image rows)
    assert lj["disparity_mapping"]["occlusion_layer_pixels"] > 0
    assert np.load(lens / "inputs" / "intensity.npy").shape == (36, 48)
    assert lj["setup"]["image_shape"] == [72, 48]
    assert lj["disparity_mapping"]["image_row_height_m"] == pytest.approx(
        2 * lj["setup"]["row_height_m"])
    assert metrics["intensity_correlation"] > 0.9  # the traced caustic follows the targets


def test_bad_background_layer(tmp_path, capsys):
    _error(["design", "--example", "circle", "--occlusion", "background", "--occlusion-amount",
            "1.5"], capsys, "--occlusion-amount", tmp_path / "o")
    _error(["design", "--example", "circle", "--occlusion", "background", "--width", "20",
            "--row-height-mm", "0.015"], capsys, "background layer halves the row height",
           tmp_path / "o")
