"""Every built-in example under the laser preset: a lens the laser can cut and a shop accepts."""

import re
import shutil
import subprocess

import numpy as np
import pytest
import trimesh

from anaglyph_caustics import api
from anaglyph_caustics.exchange.lens_json import read_lens_json
from anaglyph_caustics.geometry import geometry_from_dict
from anaglyph_caustics.geometry_types import SEG_FACET
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.process import get_process

LASER = get_process("laser")


def _admesh():
    path = shutil.which("admesh")
    if path is None:  # scripts/setup.sh --test installs it; CI must not pass without it
        pytest.fail("admesh is not installed; run scripts/setup.sh --test")
    return path


@pytest.fixture(scope="module", params=[("circle", 48), ("planes", 80), ("motorcycle", 100),
                                         ("shapes", 80)], ids=lambda p: p[0])
def laser_lens(request, tmp_path_factory):
    name, width = request.param
    enc = "srgb" if name == "motorcycle" else "linear"
    out = tmp_path_factory.mktemp(name) / "lens"
    api.design_lens(example=name, width=width, out=out, process=LASER, formats=("stl", "svg"),
                    params=DesignParameters(intensity_encoding=enc))
    return out


def test_no_lit_facet_is_narrower_than_the_laser_makes(laser_lens):
    d = read_lens_json(laser_lens / "lens.json")
    geo = geometry_from_dict(d["geometry"])
    for row in geo.rows:
        v = row.vertices
        k = row.segment_kind
        pix = row.segment_pixel
        # a prism's facet is the run of facet segments serving one pixel
        for p in np.unique(pix[k == SEG_FACET]):
            sel = np.nonzero((k == SEG_FACET) & (pix == p))[0]
            x0 = v[sel, 0].min()
            x1 = v[(sel + 1) % len(v), 0].max()
            assert x1 - x0 >= LASER.min_feature * (1 - 1e-9)
    assert d["geometry"]["reports"]["narrow_prisms"] == 0


def test_no_outline_segment_is_shorter_than_a_micrometre(laser_lens):
    geo = geometry_from_dict(read_lens_json(laser_lens / "lens.json")["geometry"])
    shortest = min(float(np.hypot(*(np.roll(r.vertices, -1, axis=0) - r.vertices).T).min())
                   for r in geo.rows)
    assert shortest >= 1e-6


def test_lens_stl_is_watertight_and_admesh_finds_no_degenerate_facet(laser_lens):
    mesh = trimesh.load(laser_lens / "lens.stl")
    assert mesh.is_watertight and mesh.is_winding_consistent
    out = subprocess.run([_admesh(), str(laser_lens / "lens.stl")], capture_output=True,
                         check=True, timeout=300).stdout.decode("utf-8", "replace")
    assert int(re.search(r"Degenerate facets\s*:\s*(\d+)", out).group(1)) == 0
    assert int(re.search(r"Number of parts\s*:\s*(\d+)", out).group(1)) == 1
