"""Tests of anaglyph_caustics.scene: rendering a model's intensity and depth."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from anaglyph_caustics import scene
from anaglyph_caustics.errors import InputError


def _wall(albedo_rgb=None):
    """A 4 × 4 square in the plane z = 0, facing +z (a thin box: front face at z = 0)."""
    m = trimesh.creation.box(extents=(4.0, 4.0, 0.02))
    m.apply_translation((0, 0, -0.01))
    if albedo_rgb is not None:
        m.visual.face_colors = np.r_[np.asarray(albedo_rgb) * 255, 255].astype(np.uint8)
    return m


def test_depth_of_a_fronto_parallel_wall_is_its_distance():
    cam = scene.Camera(position=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov=math.radians(30))
    r = scene.render_scene(_wall(), camera=cam, width=40)
    assert r.coverage.all()  # the wall fills a 30° view at 5 m (half width 1.34 m < 2 m)
    # depth along the optical axis, not the ray length: 5 m everywhere
    np.testing.assert_allclose(r.depth, 5.0, atol=1e-5)


@pytest.mark.parametrize("elevation_deg", [0.0, 40.0, 75.0])
def test_lambert_shading_closed_form(elevation_deg):
    cam = scene.Camera(position=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov=math.radians(20))
    p = scene.SceneParameters(light_azimuth=0.0, light_elevation=math.radians(elevation_deg),
                              ambient=0.1, shadows=True)
    grey = 0.6
    r = scene.render_scene(_wall((grey, grey, grey)), camera=cam, width=24, params=p)
    # light in the camera's vertical plane, elevation θ above the view axis: n·l = cos θ
    want = round(grey * 255) / 255 * (0.1 + 0.9 * math.cos(math.radians(elevation_deg)))
    np.testing.assert_allclose(r.intensity, want, atol=2e-3)


def test_builtin_scene_render():
    r = scene.render_scene("shapes", width=64)
    h, w = r.intensity.shape
    assert (h, w) == (48, 64)
    assert 0.4 < r.coverage.mean() < 1.0
    assert (r.intensity[~r.coverage] == 0).all()
    assert (r.intensity[r.coverage] > 0).mean() > 0.99  # ambient light: lit pixels get a prism
    assert (r.depth > 0).all() and np.isfinite(r.depth).all()
    # the floor recedes: lower rows are nearer than upper rows of the floor
    col = r.depth[:, w // 2][r.coverage[:, w // 2]]
    assert col[-1] < col[0]
    # cast shadows darken part of the floor below the ambient-free value
    r0 = scene.render_scene("shapes", width=64, params=scene.SceneParameters(shadows=False))
    assert (r.intensity <= r0.intensity + 1e-12).all()
    assert (r.intensity < r0.intensity - 0.05).sum() > 10


@pytest.mark.parametrize("ext", [".obj", ".ply", ".stl", ".glb", ".off"])
def test_model_files_render_like_the_mesh(tmp_path, ext):
    mesh = scene.builtin_scene("shapes")
    path = tmp_path / f"model{ext}"
    mesh.export(path)
    cam = scene.Camera(azimuth=math.radians(20))
    a = scene.render_scene(mesh, camera=cam, width=48)
    b = scene.render_scene(path, camera=cam, width=48)
    np.testing.assert_array_equal(a.coverage, b.coverage)
    np.testing.assert_allclose(a.depth, b.depth, rtol=1e-5)


def test_bad_models(tmp_path):
    with pytest.raises(InputError, match="unknown extension"):
        scene.render_scene(tmp_path / "m.xyz")
    with pytest.raises(InputError, match="does not exist"):
        scene.render_scene(tmp_path / "missing.obj")
    junk = tmp_path / "junk.glb"
    junk.write_bytes(b"not a model at all")
    with pytest.raises(InputError, match="cannot be read|no triangles"):
        scene.render_scene(junk)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(InputError, match="cannot be read|no triangles"):
        scene.render_scene(empty)
    with pytest.raises(InputError, match="unknown built-in scene"):
        scene.builtin_scene("dragon")


def test_camera_that_sees_nothing():
    cam = scene.Camera(position=(0.0, 0.0, 5.0), target=(0.0, 0.0, 10.0))
    with pytest.raises(InputError, match="sees none"):
        scene.render_scene(_wall(), camera=cam, width=16)


def test_bad_camera_and_parameters():
    with pytest.raises(InputError, match="field of view"):
        scene.Camera(fov=math.radians(179))
    with pytest.raises(InputError, match="elevation"):
        scene.Camera(elevation=math.radians(90))
    with pytest.raises(InputError, match="ambient"):
        scene.SceneParameters(ambient=1.0)
    with pytest.raises(InputError, match="at least 8"):
        scene.render_scene(_wall(), width=4)
