import math

import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.process import (
    PROCESS_NAMES,
    SEGMENT_TOLERANCE_MAX,
    FabricationProcess,
    get_process,
)


def test_laser_preset_has_the_papers_numbers():
    p = get_process("laser")
    # §5: laser radius about 0.15 mm, rows cut from 4 mm acrylic
    assert p.tool_radius == pytest.approx(0.15e-3)
    assert p.min_feature == pytest.approx(0.15e-3)
    assert p.sheet_thickness == pytest.approx(4e-3)
    assert p.kerf == pytest.approx(2 * p.tool_radius)
    # the paper's "around 6 minutes" a row at the preset speed is a 1.8 m path
    assert 1.8 / p.cutting_speed == pytest.approx(360.0)


@pytest.mark.parametrize("name", PROCESS_NAMES)
def test_every_preset_round_trips_through_its_dict(name):
    p = get_process(name)
    assert FabricationProcess.from_dict(p.to_dict()) == p
    assert p.segment_tolerance <= SEGMENT_TOLERANCE_MAX


def test_overrides_replace_fields_and_none_keeps_the_preset():
    p = get_process("laser", sheet_thickness=3e-3, tool_radius=None)
    assert p.sheet_thickness == pytest.approx(3e-3)
    assert p.tool_radius == pytest.approx(0.15e-3)
    assert get_process("ideal").is_ideal and not p.is_ideal


@pytest.mark.parametrize(
    "changes, words",
    [
        (dict(sheet_thickness=3.7e-3), "not a stock thickness"),
        (dict(segment_tolerance=2e-6), "above 1 µm"),
        (dict(tool_radius=-1e-4), "non-negative"),
        (dict(tool_radius=0.15), "millimetres"),
        (dict(tool_radius=math.nan), "finite"),
        (dict(bed_size=(0.2, 0.2)), "three lengths"),
        (dict(edge_radius=1e-3), "edge's diameter"),
    ],
)
def test_bad_settings_are_refused_with_the_fix(changes, words):
    with pytest.raises(InputError, match=words):
        get_process("laser", **changes)


def test_unknown_process_and_setting_are_refused():
    with pytest.raises(InputError, match="unknown; use one of laser"):
        get_process("waterjet")
    with pytest.raises(InputError, match="unknown process setting"):
        get_process("laser", beam=1.0)
