"""The intensity image as linear light (the paper) or as a photograph's sRGB values."""

import numpy as np
import pytest

from anaglyph_caustics import cli
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.exchange.lens_json import read_lens_json
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.targets import physical_targets


def _srgb_decode(v):
    # IEC 61966-2-1, written out independently of the package
    v = np.asarray(v, dtype=float)
    out = np.empty_like(v)
    lo = v <= 0.04045
    out[lo] = v[lo] / 12.92
    out[~lo] = ((v[~lo] + 0.055) / 1.055) ** 2.4
    return out


def test_srgb_values_are_decoded_to_linear_light():
    inten = np.linspace(0.0, 1.0, 24).reshape(4, 6)
    cue = np.arange(24, dtype=float).reshape(4, 6)
    lin = physical_targets(inten, cue, DesignParameters())
    srgb = physical_targets(inten, cue, DesignParameters(intensity_encoding="srgb"))
    np.testing.assert_allclose(lin.intensity, inten)
    np.testing.assert_allclose(srgb.intensity, _srgb_decode(inten), rtol=1e-12)
    # mid-grey 0.5 of a photo is about 21 % of the light of white
    assert srgb.intensity.ravel()[np.argmin(abs(inten.ravel() - 0.5))] < 0.25
    # the depth mapping does not depend on the encoding
    np.testing.assert_allclose(lin.disparity, srgb.disparity)


def test_unknown_encoding_is_refused():
    with pytest.raises(InputError, match="intensity encoding 'gamma' is unknown"):
        DesignParameters(intensity_encoding="gamma")


def test_cli_records_the_encoding_and_designs_for_linear_light(tmp_path):
    out = tmp_path / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "16", "--formats", "none",
                     "--intensity-encoding", "srgb", "-o", str(out), "-q"]) == 0
    d = read_lens_json(out / "lens.json")
    assert d["parameters"]["intensity_encoding"] == "srgb"
    inputs = np.load(out / "inputs" / "intensity.npy")
    target = np.array(d["pixels"]["target_intensity"], dtype=float).reshape(inputs.shape)
    # inputs/intensity.npy is stored in single precision
    np.testing.assert_allclose(target, _srgb_decode(inputs), rtol=1e-6)


def test_demo_designs_for_the_photographs_linear_light_unless_told(tmp_path):
    args = cli.build_parser().parse_args(["demo", "-o", str(tmp_path / "d")])
    assert cli.design_parameters(args).intensity_encoding == "srgb"
    args = cli.build_parser().parse_args(["demo", "-o", str(tmp_path / "d"),
                                          "--intensity-encoding", "linear"])
    assert cli.design_parameters(args).intensity_encoding == "linear"
    args = cli.build_parser().parse_args(["design", "--example", "circle", "-o", str(tmp_path)])
    assert cli.design_parameters(args).intensity_encoding == "linear"
