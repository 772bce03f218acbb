"""The §5 post-processing through the command line and lens.json."""

import json

import numpy as np

from anaglyph_caustics import cli
from anaglyph_caustics.exchange.lens_json import read_lens_json


def test_postprocess_closes_gaps_and_records_its_report(tmp_path):
    out = tmp_path / "lens"
    rc = cli.main(["design", "--example", "circle", "--width", "24", "--postprocess",
                   "--formats", "none", "-o", str(out), "-q"])
    assert rc == 0
    d = read_lens_json(out / "lens.json")
    rep = d["postprocess"]
    assert rep["gaps_closed"] > 0
    assert rep["max_overlap_m"] <= 1e-9
    assert rep["max_landing_miss_m"] <= 1e-9
    assert rep["max_disparity_error"] <= rep["parameters"]["max_disparity_error"] + 1e-12
    run = json.loads((out / "run.json").read_text())
    assert run["parameters"]["postprocess"]["close_gaps"] is True
    # the written prisms are the post-processed ones: no overlap within any row
    px = d["pixels"]
    x = np.array(px["prism_x"], dtype=float)
    w = np.array(px["prism_width"], dtype=float)
    row = np.array(px["row"])
    for r in np.unique(row):
        sel = (row == r) & np.isfinite(x) & (w > 0)
        order = np.argsort(x[sel])
        lo = (x[sel] - w[sel] / 2)[order]
        hi = (x[sel] + w[sel] / 2)[order]
        assert np.all(lo[1:] - hi[:-1] >= -1e-9)


def test_postprocess_flags_need_the_switch(tmp_path, capsys):
    rc = cli.main(["design", "--example", "circle", "--no-swap", "-o", str(tmp_path / "x")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--no-swap needs --postprocess" in err[0]
    assert not (tmp_path / "x").exists()
