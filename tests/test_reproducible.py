"""Identical input gives identical files (the brief's reproducibility rule), end to end."""

import hashlib
import json

from anaglyph_caustics import cli

# run.json records the command line (which names the output folder) and the stage times
VARYING = {"run.json"}


def _digests(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_two_design_runs_write_identical_files(tmp_path):
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        assert cli.main(["design", "--example", "circle", "--width", "16", "-o", str(out),
                         "-q"]) == 0
    da, db = _digests(outs[0]), _digests(outs[1])
    assert da.keys() == db.keys()
    assert {"lens.json", "preview.png", "rows.svg", "rows.dxf", "lens.stl", "lens.3mf"} <= set(da)
    differing = {k for k in da if da[k] != db[k]}
    assert differing <= VARYING, differing
    # what run.json records apart from the folder name and the times is the same too
    ra, rb = (json.loads((o / "run.json").read_text()) for o in outs)
    assert ra["parameters"] == rb["parameters"] and ra["source"] == rb["source"]


def test_a_different_parameter_changes_the_lens(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["design", "--example", "circle", "--width", "16", "-o", str(a), "-q",
                     "--formats", "none"]) == 0
    assert cli.main(["design", "--example", "circle", "--width", "16", "-o", str(b), "-q",
                     "--formats", "none", "--intensity", "1.5"]) == 0
    assert (a / "lens.json").read_bytes() != (b / "lens.json").read_bytes()
