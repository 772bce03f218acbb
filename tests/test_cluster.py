"""Tracing on a Dask LocalCluster of 2 worker processes: same bits, survives a lost worker."""

import os
import signal

import numpy as np
import pytest
from test_tracer import PX
from test_tracer_geometries import PMMA, synthetic_lens

distributed = pytest.importorskip("distributed")

from anaglyph_caustics.simulation import SimulationParameters  # noqa: E402
from anaglyph_caustics.simulation.cluster import photon_units, trace_units  # noqa: E402
from anaglyph_caustics.simulation.tracer import TraceLens, trace  # noqa: E402

W, H = 12, 3


def _kw():
    px = (np.arange(W) + 0.5 - W / 2) * PX
    py = (H / 2 - np.arange(H) - 0.5) * PX
    return dict(material=PMMA, pixel_x=px, pixel_y=py, pixel_size=PX, pixel_height=PX,
                screen_distance=0.2)


def _lens(geometry):
    return TraceLens(geometry, **_kw())


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=50)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def lens():
    return synthetic_lens(width_px=W, height_px=H, mean_shift=0.3, inactive=0.3, seed=5)


PARAMS = SimulationParameters(photons=160_000, seed=7, batch_size=15_000,
                              screen_distances=(0.18, 0.2, 0.23), fill_weight=0.3)


def _same(a, b):
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.label_moments, b.label_moments)
    for name in ("emitted", "to_screen_direct", "to_screen_ghost", "returned_up", "lost_side",
                 "stray_max_bounces"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.weighted_fates == b.weighted_fates


def test_units_tile_the_run():
    assert photon_units(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert photon_units(3, 5) == [(0, 3)]


def test_cluster_run_is_bit_identical_to_the_local_run(client, lens):
    local = trace_units(_lens(lens), PARAMS, unit=20_000)
    remote = trace_units(_lens(lens), PARAMS, unit=20_000, client=client)
    _same(remote, local)
    # and the units add up to the one-piece run: the same photons, other summation order
    whole = trace(_lens(lens), PARAMS)
    for name in ("to_screen_direct", "to_screen_ghost", "returned_up"):
        assert getattr(local, name) == getattr(whole, name)
    np.testing.assert_allclose(local.images, whole.images, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(local.label_moments, whole.label_moments, rtol=1e-9,
                               atol=1e-300)


def test_run_carries_on_when_a_worker_is_killed(client, lens):
    local = trace_units(_lens(lens), PARAMS, unit=10_000)
    pids = client.run(os.getpid)  # worker address -> its process
    killed = []

    def kill_one(k):
        if not killed:  # after the first unit: the others are still to run or running
            victim = sorted(pids)[0]
            killed.append(victim)
            os.kill(pids[victim], signal.SIGKILL)

    remote = trace_units(_lens(lens), PARAMS, unit=10_000, client=client,
                         on_unit_done=kill_one)
    assert killed
    assert pids[killed[0]] not in client.run(os.getpid).values()  # that process is gone
    _same(remote, local)


def test_simulate_command_on_the_cluster(client, tmp_path):
    import json

    from anaglyph_caustics import cli

    lens_dir = tmp_path / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "12", "--formats", "none",
                     "-o", str(lens_dir), "-q"]) == 0
    common = ["--photons", "60000", "--seed", "3", "-q"]
    assert cli.main(["simulate", str(lens_dir), *common]) == 0
    here = json.loads((lens_dir / "simulation" / "metrics.json").read_text())
    i_here = np.load(lens_dir / "simulation" / "measured_intensity.npy")
    address = client.scheduler.address
    assert cli.main(["simulate", str(lens_dir), *common, "--scheduler", address,
                     "--unit-photons", "25000"]) == 0
    there = json.loads((lens_dir / "simulation" / "metrics.json").read_text())
    assert there["photons"] == here["photons"]  # the same photons met the same fates
    np.testing.assert_allclose(np.load(lens_dir / "simulation" / "measured_intensity.npy"),
                               i_here, rtol=1e-9)
    assert cli.main(["simulate", str(lens_dir), *common, "--scheduler",
                     "tcp://127.0.0.1:9"]) == 2  # nobody there: a one-line error


def test_sweep_cells_on_the_cluster_equal_the_local_sweep(client):
    from anaglyph_caustics.design import design
    from anaglyph_caustics.examples import load_example
    from anaglyph_caustics.parameters import DesignParameters, Setup
    from anaglyph_caustics.report.sweep import sweep_table

    inten, cue, info = load_example("circle", width=16)
    des = design(inten, cue, DesignParameters(setup=Setup(0.2, 0.2 / 16)),
                 cue_kind=info["cue_kind"])
    grid = ((0.8, 1.4), (0.6, 0.9))
    e_here, t_here = sweep_table(des, *grid)
    e_there, t_there = sweep_table(des, *grid, client=client)
    assert e_there == e_here and len(t_there) == 4
    for a, b in zip(t_there, t_here, strict=True):
        np.testing.assert_array_equal(a, b)
