"""The background layer of §6.3 traced: it lights the gap that one eye sees beside a near bar.

"Another option is to use further pixels on a separate layer to add some background
pixels" (Lancelle et al. 2016, §6.3). A near bar stands in front of a background; in the
cyan view (x + d/2) a gap of Δ/2 pixels opens between the bar's right edge and the
background (:mod:`anaglyph_caustics.remedies`). The lens is designed with and without the
layer, traced with the photon tracer, and the cyan light in the gap is compared with the
background's: without the layer the gap gets less than 0.6 of the background's cyan
light, with it more than 0.9.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from anaglyph_caustics import api
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.simulation.parameters import SimulationParameters

W, H, LO, HI = 48, 6, 18, 30  # the bar: columns LO..HI-1


@pytest.fixture(scope="module")
def bar_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bar")
    inten = np.full((H, W), 0.5)
    inten[:, LO:HI] = 0.9
    cue = np.zeros((H, W))
    cue[:, LO:HI] = 1.0  # disparity cue: larger = nearer
    np.save(d / "i.npy", inten)
    np.save(d / "c.npy", cue)
    return d / "i.npy", d / "c.npy"


def _cyan_columns(lens):
    """Cyan energy per image column on the design screen, summed over the rows."""
    m = json.loads((lens / "simulation" / "metrics.json").read_text())
    img = np.load(lens / "simulation" / "screen_image.npy")
    cyan = img[..., m["channel_names"].index("cyan")].sum(axis=0)
    x0, x1, _, _ = m["screens"]["grid_extent_m"]
    x = x0 + (np.arange(cyan.size) + 0.5) * (x1 - x0) / cyan.size
    col = np.floor(x / 1e-3 + W / 2).astype(int)  # pixel size 1 mm, image centred on x = 0
    ok = (col >= 0) & (col < W)
    return np.bincount(col[ok], weights=cyan[ok], minlength=W)


@pytest.mark.parametrize("occlusion", ["none", "background"])
def test_traced_background_layer_lights_the_cyan_gap(tmp_path, bar_files, occlusion):
    lens = tmp_path / "lens"
    api.design_lens(*bar_files, out=lens, formats=(),
                    params=DesignParameters(occlusion=occlusion))
    api.simulate(lens, SimulationParameters(photons=200_000, seed=1, screen_distances=(0.2,)))
    c = _cyan_columns(lens)
    scale = json.loads((lens / "lens.json").read_text())["disparity_mapping"]
    dmax_px = scale["max_disparity_m"] / 1e-3
    # closed form: the bar's cyan image ends at HI - dmax/2 (columns), the background's
    # starts at HI + dmax/2; the whole columns inside that gap
    gap = slice(int(np.ceil(HI - dmax_px / 2)), int(np.floor(HI + dmax_px / 2)))
    assert gap.stop - gap.start >= 3
    back = c[HI + 8:W - 4].mean()
    ratio = c[gap].mean() / back
    print(f"{occlusion}: cyan light in the gap / background = {ratio:.3f}")
    # the traced caustic blurs the gap's sides (each prism's light spreads over the cyan
    # filter's band; 0.43 without the layer at this seed), the layer fills it (1.22)
    if occlusion == "none":
        assert ratio < 0.6
    else:
        assert ratio > 0.9
