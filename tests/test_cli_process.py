"""`design --process`: the fabrication process on the command line."""

import json

import pytest

from anaglyph_caustics import cli
from anaglyph_caustics.exchange.lens_json import read_lens_json


def _err_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_design_with_the_laser_preset_records_the_process(tmp_path, capsys):
    out = tmp_path / "lens"
    rc = cli.main(["design", "--example", "circle", "--width", "40", "--process", "laser",
                   "--caustic-width-mm", "120", "--sheet-thickness-mm", "3",
                   "--formats", "svg", "-o", str(out), "-q"])
    assert rc == 0, capsys.readouterr().err
    d = read_lens_json(out / "lens.json")
    assert d["process"]["name"] == "laser"
    assert d["process"]["sheet_thickness_m"] == pytest.approx(3e-3)
    setup = d["parameters"]["setup"]
    # rows as high as the sheet, the caustic 120 mm wide over 40 columns
    assert setup["row_height_m"] == pytest.approx(3e-3)
    assert setup["pixel_size_m"] == pytest.approx(0.12 / 40)
    c = d["constrained_design"]
    assert c["clearance_shortfall_m"] <= 1e-9
    assert d["geometry"]["reports"]["narrow_prisms"] == 0
    assert d["geometry"]["reports"]["smallest_segment_m"] >= 1e-6
    run = json.loads((out / "run.json").read_text())
    assert run["parameters"]["process"]["tool_radius_m"] == pytest.approx(0.15e-3)
    assert run["parameters"]["caustic_width_m"] == pytest.approx(0.12)


@pytest.mark.parametrize("argv, words", [
    (["--tool-radius-mm", "0.1"], "--tool-radius-mm needs --process"),
    (["--caustic-width-mm", "100"], "--caustic-width-mm needs --process"),
    (["--process", "laser", "--sheet-thickness-mm", "3.3"], "not a stock thickness"),
    (["--process", "laser", "--stock-mm", "3.3", "--sheet-thickness-mm", "3.3"],
     None),
    (["--process", "waterjet"], "invalid choice"),
    (["--process", "laser", "--tool-radius-mm", "-1"], "non-negative"),
])
def test_process_options_are_checked(tmp_path, capsys, argv, words):
    out = tmp_path / "lens"
    rc = cli.main(["design", "--example", "circle", "--width", "24", "--formats", "none",
                   "-o", str(out), "-q", *argv])
    err = capsys.readouterr().err
    if words is None:  # a stock the user has: accepted
        assert rc == 0, err
        return
    assert rc == 2
    assert words in _err_line(err)
    assert not out.exists()
