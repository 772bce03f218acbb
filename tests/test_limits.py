"""Resource bounds (anaglyph_caustics.limits): estimates checked before allocation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anaglyph_caustics import cli, limits
from anaglyph_caustics.errors import InputError


def test_sizes_and_durations_read_as_a_person_would_write_them():
    assert limits.format_bytes(512) == "512 B"
    assert limits.format_bytes(3 * 2**30) == "3.0 GiB"
    assert limits.format_bytes(928 * 2**40) == "928.0 TiB"
    assert limits.format_duration(40) == "40 s"
    assert limits.format_duration(12 * 60) == "12 min"
    assert limits.format_duration(1e15 / 1e7) == "3.17 years"


def test_check_memory_names_the_size_the_budget_and_the_fix(monkeypatch):
    monkeypatch.setattr(limits, "memory_budget", lambda: 2**30)
    limits.check_memory("x", 2**30, "fix it")  # at the budget: fine
    with pytest.raises(InputError, match=r"x would need 1\.5 GiB of memory, more than the "
                                         r"1\.0 GiB .*; fix it"):
        limits.check_memory("x", 1.5 * 2**30, "fix it")
    with pytest.raises(InputError, match="unbounded"):
        limits.check_memory("x", math.inf, "fix it")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A designed lens folder and its design and geometry."""
    from anaglyph_caustics import api
    from anaglyph_caustics.exchange.lens_folder import read_lens_folder

    out = tmp_path_factory.mktemp("lim") / "lens"
    api.design_lens(example="circle", width=8, out=out, formats=())
    lens = read_lens_folder(out)
    return out, lens.design, lens.geometry


def test_lens_width_bound_holds_for_a_real_design(tiny):
    # the bound (pixels' span + 2 z_h tan δ_max + margins) against the built outlines
    _, design, geometry = tiny
    x = np.concatenate([np.asarray(r.vertices)[:, 0] for r in geometry.rows])
    end_margin = geometry.parameters.get("end_margin_m", 5e-3)
    bound = limits.lens_width_bound(design.shape[1], design.params, end_margin)
    assert x.max() - x.min() <= bound * (1 + 1e-9)


def test_design_too_large_for_memory_is_exit_2_before_the_design(tmp_path, monkeypatch,
                                                                  capsys):
    # the outlines of this lens take about 0.35 MiB, its history of 10 iterations 264 B
    monkeypatch.setattr(limits, "memory_budget", lambda: 100 * 1024)
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["design", "--example", "circle", "--width", "8", "-o", "big", "-q",
                   "--max-iterations", "10"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "row outlines of a lens about" in err[0] and "would need" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_simulation_too_large_for_memory_is_exit_2_before_tracing(tiny, monkeypatch, capsys):
    out, _, _ = tiny
    monkeypatch.setattr(limits, "memory_budget", lambda: 2**20)
    rc = cli.main(["simulate", str(out), "--screens", "100:300:50", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "the tracer's 51 screen(s)" in err[0] and "would need" in err[0]
    assert not (out / "simulation").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_eta_is_reported_once_after_the_first_of_several_batches(tiny):
    from anaglyph_caustics import api
    from anaglyph_caustics.simulation import SimulationParameters

    out, _, _ = tiny
    seen = []
    api.simulate(out, SimulationParameters(photons=30_000, batch_size=10_000, seed=1),
                 eta=seen.append)
    assert len(seen) == 1 and seen[0] > 0
    seen.clear()
    api.simulate(out, SimulationParameters(photons=10_000, batch_size=10_000, seed=1),
                 eta=seen.append)
    assert seen == []  # one batch: nothing left to estimate


def test_long_traces_print_their_estimate(capsys):
    cli._print_eta(10)
    assert capsys.readouterr().err == ""
    cli._print_eta(600)
    assert capsys.readouterr().err.strip() == (
        "tracing: about 10 min left (estimated from the first batch)")


def test_photon_bound_needs_photons_ok():
    args = cli.build_parser().parse_args(["simulate", "x", "--photons", "2e10"])
    with pytest.raises(InputError, match=r"about 33 min .*--photons-ok"):
        cli.check_options(args)
    args = cli.build_parser().parse_args(["simulate", "x", "--photons", "2e10",
                                          "--photons-ok"])
    cli.check_options(args)  # accepted
