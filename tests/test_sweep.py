import json

import numpy as np
import pytest

from anaglyph_caustics import cli
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.report.sweep import run_sweep, sweep_table


@pytest.fixture(scope="module")
def circle_design():
    from anaglyph_caustics import design, examples
    from anaglyph_caustics.parameters import DesignParameters, Setup

    inten, cue, info = examples.load_example("circle", width=16)
    params = DesignParameters(setup=Setup(pixel_size=0.2 / 16))
    return design.design(inten, cue, params, cue_kind=info["cue_kind"])


def test_table_follows_the_paper_trends(circle_design):
    s_vals, w_vals = (0.5, 1.0, 2.0), (0.5, 0.97)
    entries, tiles = sweep_table(circle_design, s_vals, w_vals)
    assert len(entries) == len(tiles) == 6
    grid = {(e["error_balance"], e["overall_intensity"]): e for e in entries}
    for w in w_vals:
        ei = [grid[(w, s)]["intensity_error"]["mean"] for s in s_vals]
        # Fig. 14 left: a larger S means more overlaps and larger local errors
        assert ei[0] <= ei[1] <= ei[2] and ei[2] > ei[0]
        ov = [grid[(w, s)]["initial_overlaps"] for s in s_vals]
        assert ov[0] <= ov[1] <= ov[2]
    for s in (1.0, 2.0):
        lo, hi = grid[(0.5, s)], grid[(0.97, s)]
        # Fig. 14 right: ω^l near 1 trades intensity errors for disparity errors
        assert hi["intensity_error"]["mean"] < lo["intensity_error"]["mean"]
        assert hi["disparity_error"]["mean"] > lo["disparity_error"]["mean"]
    for e in entries:
        for k in ("intensity_error", "disparity_error"):
            assert 0 <= e[k]["mean"] <= e[k]["p95"] <= e[k]["max"]


def test_tiles_carry_the_light_of_eq7(circle_design):
    from anaglyph_caustics.design import relax_again

    s = 0.5
    entries, tiles = sweep_table(circle_design, (s,), (0.9,))
    tile = tiles[0]
    d = relax_again(circle_design, overall_intensity=s, error_balance=0.9)
    h, w = d.shape
    k = tile.shape[1] / w  # supersampling of the preview grid
    assert tile.max() < 1.0  # nothing clipped at S = 0.5
    # the light on the screen, relative to the sunlit screen, is S·I_o per pixel area
    # (within 2 %: part of the border pixels' light lands beyond the image's edge)
    expected = s * np.sum(np.where(d.active, d.designed_intensity, 0.0)) * k * k
    assert tile[..., 0].sum() == pytest.approx(expected, rel=0.02)
    assert tile[..., 1].sum() == pytest.approx(expected, rel=0.02)
    assert tile[..., 0].sum() <= expected * (1 + 1e-9)


def test_bad_values_leave_nothing(tmp_path):
    out = tmp_path / "sw"
    with pytest.raises(InputError, match="between 0 and 1"):
        run_sweep(example="circle", width=12, out=out, error_balances=(0.5, 1.2))
    with pytest.raises(InputError, match="positive"):
        run_sweep(example="circle", width=12, out=out, overall_intensities=(-1.0,))
    assert list(tmp_path.iterdir()) == []


def test_cli_sweep_writes_image_plot_and_table(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = cli.main(["sweep", "--example", "circle", "--width", "12", "-o", str(out),
                   "--intensities", "0.5,1.5", "--error-balances", "0.8,0.95", "-q"])
    o, e = capsys.readouterr()
    assert rc == 0 and o == "" and e == ""
    for name in ("sweep.png", "sweep_errors.png", "sweep.json"):
        assert (out / name).is_file()
    table = json.loads((out / "sweep.json").read_text())
    assert table["overall_intensities_S"] == [0.5, 1.5]
    assert table["error_balances_omega_l"] == [0.8, 0.95]
    assert [(r["error_balance"], r["overall_intensity"]) for r in table["runs"]] == [
        (0.8, 0.5), (0.8, 1.5), (0.95, 0.5), (0.95, 1.5)]


def test_cli_sweep_of_a_lens_folder(tmp_path, capsys):
    lens = tmp_path / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "8", "-o", str(lens), "-q",
                     "--formats", "none"]) == 0
    assert cli.main(["sweep", str(lens), "--intensities", "1", "--error-balances", "0.9",
                     "-q"]) == 0
    assert (lens / "sweep" / "sweep.png").is_file()
    # a second run needs --force
    rc = cli.main(["sweep", str(lens), "--intensities", "1", "--error-balances", "0.9", "-q"])
    assert rc == 2 and "--force" in capsys.readouterr().err


def test_cli_sweep_needs_an_input(tmp_path, capsys):
    rc = cli.main(["sweep", "-o", str(tmp_path / "x"), "-q"])
    assert rc == 2 and "LENS_DIR" in capsys.readouterr().err


def test_sweep_fills_a_depth_cue_as_design_does(tmp_path, monkeypatch):
    # a Middlebury .pfm row with +inf holes: a depth cue fills each hole with the farther
    # (larger) neighbour, a disparity cue with the smaller; design and sweep must agree
    from test_inputs import write_pfm

    from anaglyph_caustics import design as design_mod

    row = [5.0, np.inf, np.inf, 2.0, np.inf, 7.0, np.inf]
    cue = write_pfm(tmp_path / "d.pfm", [row, row])
    inten = tmp_path / "i.npy"
    np.save(inten, np.full((2, 7), 0.5))
    seen = []
    real = design_mod.design

    def spy(intensity, cue, params, **kw):
        seen.append((np.array(cue), kw.get("cue_kind")))
        return real(intensity, cue, params, **kw)

    monkeypatch.setattr(design_mod, "design", spy)
    assert cli.main(["design", str(inten), str(cue), "--cue-kind", "depth", "-o",
                     str(tmp_path / "lens"), "--formats", "none", "-q"]) == 0
    assert cli.main(["sweep", str(inten), str(cue), "--cue-kind", "depth", "-o",
                     str(tmp_path / "sw"), "--intensities", "1", "--error-balances", "0.9",
                     "-q"]) == 0
    filled = [[5, 5, 5, 2, 7, 7, 7]] * 2
    (d_cue, d_kind), (s_cue, s_kind) = seen
    assert d_kind == s_kind == "depth"
    np.testing.assert_array_equal(d_cue, filled)
    np.testing.assert_array_equal(s_cue, filled)
    np.testing.assert_array_equal(np.load(tmp_path / "lens" / "inputs" / "cue.npy"), filled)
