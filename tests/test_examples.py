"""Tests of anaglyph_caustics.examples: the built-in example inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.examples import EXAMPLES, load_example
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.targets import CUE_KINDS, physical_targets

DEFAULT_SHAPES = {"motorcycle": (270, 400), "circle": (48, 48), "planes": (80, 120),
                  "shapes": (90, 120)}


@pytest.fixture(scope="module")
def loaded():
    return {name: load_example(name) for name in EXAMPLES}


def test_names():
    assert set(EXAMPLES) == set(DEFAULT_SHAPES)
    assert all(isinstance(v, str) and v and "\n" not in v for v in EXAMPLES.values())


@pytest.mark.parametrize("name", sorted(DEFAULT_SHAPES))
def test_example_shapes_values_and_info(loaded, name):
    inten, cue, info = loaded[name]
    assert inten.shape == cue.shape == DEFAULT_SHAPES[name]
    assert inten.dtype == cue.dtype == np.float64
    assert np.isfinite(inten).all() and np.isfinite(cue).all()
    assert inten.min() >= 0 and inten.max() <= 1
    assert (inten > 0).mean() > 0.9  # nearly every pixel gets a prism
    assert np.ptp(cue) > 0
    info2 = json.loads(json.dumps(info))
    assert info2["name"] == name and info2["cue_kind"] in CUE_KINDS
    assert info2["size"] == list(inten.shape)
    for key in ("source", "credit", "licence", "original_size", "description"):
        assert info2[key]
    s = info2["suggested_setup"]
    assert s["pixel_size_m"] * inten.shape[1] == pytest.approx(s["screen_distance_m"])
    t = physical_targets(inten, cue, DesignParameters(), cue_kind=info["cue_kind"])
    assert np.abs(t.disparity).max() == pytest.approx(t.scale["max_disparity_m"])


def test_motorcycle_is_the_middlebury_pair_filled_and_resized(loaded):
    from skimage import data

    left, _, disp = data.stereo_motorcycle()
    inten, cue, info = loaded["motorcycle"]
    assert info["original_size"] == [500, 741]
    assert info["invalid_pixels_filled"] == int(np.isinf(disp).sum()) > 0
    # mean luminance and the disparity range survive the resizing
    lum = (left / 255.0) @ np.array([0.2126, 0.7152, 0.0722])
    assert inten.mean() == pytest.approx(lum.mean(), abs=0.01)
    finite = disp[np.isfinite(disp)]
    assert cue.max() <= finite.max() * 400 / 741 * (1 + 1e-9)
    assert cue.min() >= finite.min() * 400 / 741 * (1 - 1e-9)
    assert np.median(cue) == pytest.approx(np.median(finite) * 400 / 741, rel=0.1)


def test_motorcycle_width_and_full_resolution():
    inten, cue, info = load_example("motorcycle", width=100)
    assert inten.shape == cue.shape == (67, 100)
    assert info["suggested_setup"]["pixel_size_m"] == pytest.approx(0.002)
    full, cue_full, _ = load_example("motorcycle", width=741)
    assert full.shape == (500, 741)
    from skimage import data

    left = data.stereo_motorcycle()[0]
    np.testing.assert_allclose(
        full, (left / 255.0) @ np.array([0.2126, 0.7152, 0.0722]), atol=1e-12
    )
    assert np.isfinite(cue_full).all()


def test_motorcycle_files_read_directly_are_scikit_images_arrays(tmp_path, monkeypatch):
    from skimage import data

    from anaglyph_caustics.examples import _motorcycle_left_and_disparity

    left, _, disp = data.stereo_motorcycle()
    got_left, got_disp = _motorcycle_left_and_disparity()
    assert got_left.dtype == left.dtype and got_disp.dtype == disp.dtype
    np.testing.assert_array_equal(got_left, left)
    np.testing.assert_array_equal(got_disp, disp)  # NaN and inf in the same places
    # without the shipped files: through stereo_motorcycle itself
    calls = []
    monkeypatch.setattr(data, "data_dir", str(tmp_path))
    monkeypatch.setattr(data, "stereo_motorcycle",
                        lambda: calls.append(1) or (left, left, disp))
    again_left, again_disp = _motorcycle_left_and_disparity()
    assert calls == [1] and again_left is left and again_disp is disp


def test_circle_disc_in_front_of_background(loaded):
    inten, cue, info = loaded["circle"]
    t = physical_targets(inten, cue, DesignParameters(), cue_kind=info["cue_kind"])
    c = 24
    assert inten[c, c] == 1.0 and cue[c, c] == 1.0
    assert t.disparity[c, c] < 0  # disc in front of the screen
    assert t.disparity[0, 0] > 0  # background behind
    # the background is textured (at least two levels), the disc uniform
    assert len(np.unique(inten[:4, :])) >= 2
    disc = (
        np.hypot(np.arange(48)[:, None] + 0.5 - 24, np.arange(48)[None, :] + 0.5 - 24)
        < 0.3 * 48 - 1
    )
    np.testing.assert_array_equal(inten[disc], 1.0)


def test_planes_depth_order(loaded):
    inten, depth, info = loaded["planes"]
    assert info["cue_kind"] == "depth"
    h, w = depth.shape
    # card (1 m) < box (2.5 m) < wall (4 m) at points inside each region
    card = depth[int(0.8 * h), int(0.42 * w)]
    box = depth[int(0.3 * h), int(0.2 * w)]
    wall = depth[int(0.05 * h), int(0.45 * w)]
    assert card == pytest.approx(1.0) and box == pytest.approx(2.5) and wall == pytest.approx(4.0)
    # the tilted panel gets nearer to the right
    row = int(0.3 * h)
    panel = depth[row, int(0.58 * w) : int(0.9 * w)]
    assert np.all(np.diff(panel) < 0)
    # the floor gets nearer towards the bottom of the image
    col = int(0.95 * w)
    assert np.all(np.diff(depth[int(0.72 * h) :, col]) < 0)


def test_shapes_is_the_rendered_scene_in_its_room(loaded):
    import math

    from anaglyph_caustics import scene

    inten, depth, info = loaded["shapes"]
    assert info["cue_kind"] == "depth" and info["render"]["coverage"] == 1.0
    h, w = depth.shape
    # closed form: the centre ray of the top row's middle pixel meets the back wall's
    # front (z = -1.04 m, its tiles 4 mm proud); depth along the optical axis = the ray
    # parameter s of eye + s (fwd + v up), as up is normal to fwd
    el, half = math.radians(20.0), math.tan(math.radians(25.0))
    fwd = -np.array([0.0, math.sin(el), math.cos(el)])
    up = np.array([0.0, math.cos(el), -math.sin(el)])
    eye = np.array([0.0, 0.25, -0.1]) - 2.6 * fwd
    v = (1 - 1 / h) * half * h / w
    ray = fwd + v * up
    s_wall = (-1.04 - eye[2]) / ray[2]
    assert depth[0, w // 2] == pytest.approx(s_wall, abs=0.01)
    assert depth[-1, w // 2] < 2.2  # the bottom row sees the floor, nearer
    # the sphere in the middle stands in front of the wall: a jump in depth along its row
    row = depth[int(0.45 * h)]
    assert np.ptp(row) > 0.5
    # textured: the chequered wall gives at least two grey levels in the top rows
    assert np.ptp(inten[: h // 8]) > 0.05
    # the example is the built-in scene plus its backdrop: without the backdrop the same
    # camera sees empty pixels
    cam = scene.Camera(elevation=math.radians(20.0), fov=math.radians(50.0),
                       target=(0.0, 0.25, -0.1), distance=2.6)
    bare = scene.render_scene("shapes", camera=cam, width=w)
    assert bare.coverage.mean() < 0.95
    # and sees the same depths where the bare scene is hit (the room lies behind and
    # below it; edge pixels whose centre ray misses the bare scene may differ)
    assert np.isclose(depth, bare.depth, rtol=1e-9)[bare.coverage].mean() > 0.98


def test_examples_are_deterministic():
    for name, width in (("circle", 20), ("planes", 30)):
        a = load_example(name, width=width)
        b = load_example(name, width=width)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    assert load_example("planes", width=30)[0].shape == (20, 30)
    assert load_example("circle", width=20)[0].shape == (20, 20)


@pytest.mark.parametrize(
    "name, width, message",
    [
        ("motorcycle", 742, "between 1 and 741"),
        ("motorcycle", 0, "between 1 and 741"),
        ("motorcycle", -5, "between 1 and 741"),
        ("circle", 4, "between 8 and 4000"),
        ("planes", 2.5, "whole number of pixels"),
        ("planes", True, "whole number of pixels"),
        ("circle", "48", "whole number of pixels"),
        ("shapes", 1001, "between 8 and 1000"),
    ],
)
def test_bad_width(name, width, message):
    with pytest.raises(InputError, match=message):
        load_example(name, width=width)


def test_unknown_example_lists_names():
    with pytest.raises(InputError, match="unknown example 'teddy'; choose one of motorcycle, "
                                         "circle, planes, shapes"):
        load_example("teddy")
