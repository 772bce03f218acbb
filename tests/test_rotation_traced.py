"""Rotation parallax (§3.1), traced: a tilt sequence moves each pixel as designed."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from anaglyph_caustics.design import design
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.geometry import GeometryParameters, build_geometry
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tilt import designed_tilt_slope, tilt_tolerance, trace_tilts


@pytest.fixture(scope="module")
def rotation_lens():
    inten, cue, info = load_example("planes", width=24)
    p = DesignParameters(setup=Setup(0.2, 0.2 / 24), mode="rotation", max_angle=math.radians(30))
    d = design(inten, cue, p, cue_kind="depth")
    return d, build_geometry(d, GeometryParameters(profile="planar"))


def test_rotation_design_orders_depth_by_tilt_motion(rotation_lens):
    d, g = rotation_lens
    s = designed_tilt_slope(d, g.z_top)
    inten, depth, _ = load_example("planes", width=24)
    act = d.active
    # nearer (smaller depth) moves more per radian of tilt
    from scipy.stats import spearmanr

    assert spearmanr(s[act], -depth[act]).statistic > 0.95
    assert np.nanmax(s) / np.nanmin(s) > 1.35


def test_traced_tilt_slope_matches_the_design(rotation_lens):
    d, g = rotation_lens
    tilts = [math.radians(v) for v in (-1.0, 0.0, 1.0)]
    r = trace_tilts(d, g, tilts, SimulationParameters(photons=2_000_000, seed=4))
    print(f"tilt fit: gain {r['gain']:.4f}, parallax gain {r['parallax_gain']:.4f}, median "
          f"relative error {r['median_relative_error']:.4f} over {int(r['valid'].sum())} pixels")
    assert r["valid"].sum() > 0.9 * d.active.sum()
    assert r["gain"] == pytest.approx(1.0, abs=0.05)
    assert r["parallax_gain"] == pytest.approx(1.0, abs=0.05)
    assert r["median_relative_error"] < 0.05


def test_tilt_tolerance_statement(rotation_lens):
    d, _ = rotation_lens
    tol = tilt_tolerance(d)
    assert tol["max_alpha_rad"] == pytest.approx(math.radians(30), abs=1e-6)
    assert 10 < math.degrees(tol["tilt_limit_rad"]) < 25
    assert "total internal reflection" in tol["statement"]


def test_bad_tilts(rotation_lens):
    d, g = rotation_lens
    with pytest.raises(InputError, match="two different tilts"):
        trace_tilts(d, g, [0.0])
    with pytest.raises(InputError, match="30°"):
        trace_tilts(d, g, [0.0, math.radians(40)])
    with pytest.raises(InputError, match="sun tilt"):
        SimulationParameters(sun_tilt=1.0)


def test_cli_rotation_design_tilts_and_report(tmp_path, capsys):
    from anaglyph_caustics import cli

    lens = tmp_path / "rot"
    assert cli.main(["design", "--example", "planes", "--width", "16", "--mode", "rotation",
                     "--max-angle-deg", "30", "--profile", "planar", "--formats", "none", "-o",
                     str(lens), "-q"]) == 0
    assert cli.main(["simulate", str(lens), "--photons", "300000", "--screens", "190:210:3",
                     "--tilts=-1:1:3", "-q"]) == 0
    summary = json.loads((lens / "tilt" / "tilt.json").read_text())
    assert summary["tilts_deg"] == pytest.approx([-1.0, 0.0, 1.0])
    assert summary["gain"] == pytest.approx(1.0, abs=0.1)
    assert cli.main(["report", str(lens), "-q"]) == 0
    html = (lens / "report.html").read_text()
    assert "Tilt tolerance" in html and "Rotation parallax, traced" in html
    # bad tilts: exit 2 with one line
    assert cli.main(["simulate", str(lens), "--tilts", "5", "-q"]) == 2
    assert "at least two tilts" in capsys.readouterr().err
