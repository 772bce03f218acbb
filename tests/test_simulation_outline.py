"""lens.json's as-fabricated outline, and simulate tracing it (or the designed one)."""

import json

import numpy as np
import pytest

from anaglyph_caustics import api, cli
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.exchange import lens_json
from anaglyph_caustics.geometry import as_fabricated, geometry_from_dict
from anaglyph_caustics.process import get_process
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.run import compare_outlines

PARAMS = SimulationParameters(photons=20_000, screen_distances=(0.19, 0.2, 0.21))


def _add_as_fabricated(folder, process):
    """Write the lens's as-fabricated outline into its lens.json (as design does)."""
    d = lens_json.read_lens_json(folder / "lens.json")
    design = lens_json.design_from_dict(d)
    geometry = geometry_from_dict(d["geometry"])
    own = set(lens_json.lens_dict(design, geometry))
    extra = {k: v for k, v in d.items() if k not in own}
    fab = as_fabricated(geometry, process)
    lens_json.write_lens_json(folder / "lens.json", design, geometry, extra,
                              as_fabricated=fab)
    return geometry, fab


@pytest.fixture(scope="module")
def lens(tmp_path_factory):
    out = tmp_path_factory.mktemp("lens") / "circle"
    api.design_lens(example="circle", width=10, out=out, formats=())
    geometry, fab = _add_as_fabricated(out, get_process("laser"))
    return out, geometry, fab


def test_lens_json_round_trips_the_as_fabricated_outline(lens):
    folder, geometry, fab = lens
    back = lens_json.read_as_fabricated(folder)
    assert len(back.rows) == len(fab.rows)
    for a, b in zip(fab.rows, back.rows, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.segment_kind, b.segment_kind)
        np.testing.assert_array_equal(a.segment_pixel, b.segment_pixel)
    assert back.reports["as_fabricated"] == json.loads(json.dumps(
        fab.reports["as_fabricated"]))
    # stored in the same form as the designed rows, next to them
    d = lens_json.read_lens_json(folder / "lens.json")
    assert set(d["geometry"]["as_fabricated"]["rows"][0]) == set(d["geometry"]["rows"][0])
    assert len(d["geometry"]["rows"][0]["x_m"]) == len(geometry.rows[0].vertices)


def test_a_lens_without_a_process_has_no_as_fabricated_outline(tmp_path):
    out = tmp_path / "plain"
    api.design_lens(example="circle", width=8, out=out, formats=())
    assert lens_json.read_as_fabricated(out) is None
    with pytest.raises(InputError, match="no as-fabricated outline"):
        api.simulate(out, PARAMS.replace(outline="as-fabricated"))
    assert api.simulate(out, PARAMS)["outline"] == "as_designed"


def test_simulate_traces_the_as_fabricated_outline_by_default(lens):
    folder, _, _ = lens
    m = api.simulate(folder, PARAMS)
    saved = json.loads((folder / "simulation" / "metrics.json").read_text())
    assert m["outline"] == saved["outline"] == "as_fabricated"
    assert saved["parameters"]["outline"] is None
    m2 = api.simulate(folder, PARAMS.replace(outline="as-designed"))
    assert m2["outline"] == "as_designed"
    # the same photons through another outline: other counts
    assert m2["photons"] != m["photons"]


def test_compare_writes_both_and_sets_their_errors_side_by_side(lens):
    folder, _, _ = lens
    m = api.simulate(folder, PARAMS, compare=True)
    other = json.loads((folder / "simulation-as-designed" / "metrics.json").read_text())
    assert other["outline"] == "as_designed"
    assert set(m["comparison"]) == {"as_fabricated", "as_designed"}
    assert other["comparison"] == m["comparison"]
    assert (m["comparison"]["as_designed"]["light_throughput"]
            == other["light_throughput"])
    both = compare_outlines(folder, PARAMS)
    assert both["as_fabricated"]["photons"] == m["photons"]  # same seed, same photons
    # a run without --compare removes the old comparison
    api.simulate(folder, PARAMS)
    assert not (folder / "simulation-as-designed").exists()


def test_cli_outline_option(lens, capsys):
    folder, _, _ = lens
    assert cli.main(["simulate", str(folder), "--photons", "20000", "--screens", "190:210:3",
                     "--outline", "as-designed", "-q"]) == 0
    saved = json.loads((folder / "simulation" / "metrics.json").read_text())
    assert saved["outline"] == "as_designed"
    assert saved["parameters"]["outline"] == "as-designed"
    with pytest.raises(InputError, match="outline 'sharp' unknown"):
        SimulationParameters(outline="sharp")
