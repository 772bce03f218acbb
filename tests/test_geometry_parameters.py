"""Validation and serialisation of GeometryParameters."""

from __future__ import annotations

import math

import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.geometry import ALIGNMENTS, PROFILES, GeometryParameters


def test_defaults_are_the_papers():
    p = GeometryParameters()
    assert p.profile == "single-curved" and p.alignment == "common-height"
    assert p.min_feature == 0.15e-3  # the paper's laser cutter
    assert set(PROFILES) == {"planar", "single-curved", "double-curved"}
    assert set(ALIGNMENTS) == {"common-height", "threshold", "thick"}


@pytest.mark.parametrize(
    "change, match",
    [
        ({"profile": "curvy"}, "profile"),
        ({"alignment": "floating"}, "alignment"),
        ({"subdivisions": 0}, "subdivisions"),
        ({"subdivisions": 2.5}, "subdivisions"),
        ({"subdivisions": True}, "subdivisions"),
        ({"zigzag_tooth": 0.0}, "tooth"),
        ({"zigzag_tooth": -1e-3}, "tooth"),
        ({"zigzag_tooth": 0.1e-3}, "tooth"),  # below the min feature
        ({"min_thickness": 0.0}, "thickness"),
        ({"min_thickness": math.nan}, "thickness"),
        ({"min_feature": -1e-4}, "feature"),
        ({"end_margin": 0.0}, "margin"),
        ({"end_margin": math.inf}, "margin"),
        ({"thickness_threshold": 0.0}, "threshold"),
        ({"thickness_threshold": "3mm"}, "threshold"),
    ],
)
def test_bad_values_raise_one_line_input_errors(change, match):
    with pytest.raises(InputError, match=match) as info:
        GeometryParameters(**change)
    assert "\n" not in str(info.value)


def test_to_dict_round_trip_and_replace():
    p = GeometryParameters(profile="planar", alignment="threshold", thickness_threshold=4e-3,
                           subdivisions=5, zigzag_tooth=1e-3, min_thickness=3e-3,
                           min_feature=0.1e-3, end_margin=6e-3)
    assert GeometryParameters.from_dict(p.to_dict()) == p
    q = GeometryParameters(thickness_threshold=math.inf)
    assert q.to_dict()["thickness_threshold_m"] is None
    assert GeometryParameters.from_dict(q.to_dict()) == q
    assert p.replace(profile="double-curved").profile == "double-curved"
    with pytest.raises(InputError):
        p.replace(subdivisions=-1)
