"""Photon tracing on a Dask cluster: the photons of a run cut into units of work.

A run of N photons is cut into *units* of consecutive photon indices
(:func:`photon_units`); each unit is one call of
:func:`~anaglyph_caustics.simulation.tracer.trace` with ``photon_range`` and returns its
part of every image, moment and count. The tracer's random numbers are counter-based
(photon i of seed S has its own stream, ``_kernels.rng.photon_stream``) and its
emission strip depends on i alone, so a unit gives the same numbers on whatever worker,
thread count or machine it runs, and a unit lost with a worker is simply run again.
:func:`combine` adds the parts in unit order, so a run on a cluster gives, bit for bit,
what :func:`trace_units` gives without one (``client=None``: the same units, one after
the other, in this process).

The cluster is Dask's (``dask.distributed``, the optional extra ``[cluster]``): give the
address of a running scheduler (``tcp://host:8786``; start one with
``dask scheduler`` and workers with ``dask worker tcp://host:8786 --nthreads 1`` on
every machine that has this package installed), or a ``distributed.Client``. A worker
should have one Dask thread: the tracer parallelises each unit over the machine's cores
with numba, whose default threading layer runs one parallel kernel at a time per process.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..errors import InputError

__all__ = ["DEFAULT_UNIT_PHOTONS", "photon_units", "combine", "trace_units", "connect"]

#: Photons per unit of work (a few seconds of one machine's tracing).
DEFAULT_UNIT_PHOTONS = 5_000_000


def photon_units(photons: int, unit: int = DEFAULT_UNIT_PHOTONS) -> list:
    """Cut photon indices ``0 ... photons-1`` into ``(start, stop)`` units of ``unit``."""
    if isinstance(unit, bool) or not isinstance(unit, int) or unit < 1:
        raise InputError(f"photons per unit must be a positive integer, got {unit!r}")
    return [(a, min(a + unit, photons)) for a in range(0, photons, unit)]


def _trace_unit(lens, params, channels, photon_range):
    from .tracer import trace

    return trace(lens, params, channels=channels, photon_range=photon_range)


def combine(parts, elapsed_s: float):
    """One :class:`~.tracer.TraceResult` from the results of a run's units, in unit order.

    Images, label moments and weighted fates are added in the order of ``parts`` (so the
    sum does not depend on which unit finished first); counts are integers.

    Parameters
    ----------
    parts : sequence of TraceResult
        The units' results, in unit order (photon ranges that tile the run).
    elapsed_s : float
        Wall time of the whole run, seconds.
    """
    parts = list(parts)
    if not parts:
        raise InputError("no units to combine; trace at least one photon")
    images = np.array(parts[0].images, copy=True)
    moments = np.array(parts[0].label_moments, copy=True)
    fates = dict(parts[0].weighted_fates)
    counts = {k: 0 for k in ("emitted", "to_screen_direct", "to_screen_ghost", "returned_up",
                             "lost_side", "stray_max_bounces")}
    for k, p in enumerate(parts):
        if k:
            images += p.images
            moments += p.label_moments
            for name, v in p.weighted_fates.items():
                fates[name] += v
        for name in counts:
            counts[name] += int(getattr(p, name))
    return dataclasses.replace(
        parts[0], images=images, label_moments=moments, weighted_fates=fates,
        elapsed_s=float(elapsed_s),
        photons_per_second=counts["emitted"] / elapsed_s if elapsed_s > 0 else float("inf"),
        **counts,
    )


def connect(address):
    """Return a ``distributed.Client`` of the scheduler at ``address`` (``tcp://host:port``).

    Raises
    ------
    InputError
        dask.distributed is not installed, or no scheduler answers at ``address``.
    """
    try:
        from distributed import Client
    except ImportError as exc:
        raise InputError(
            "--scheduler needs dask.distributed; install it with "
            "pip install 'anaglyph-caustics[cluster]'"
        ) from exc
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(
            f"no Dask scheduler answers at {address} ({exc}); start one with "
            "`dask scheduler` and give its tcp://host:port"
        ) from exc


def trace_units(lens, params, *, unit: int = DEFAULT_UNIT_PHOTONS, client=None,
                on_unit_done=None, channels=None):
    """Trace a run unit by unit, on a Dask cluster or (``client=None``) here.

    Parameters
    ----------
    lens : Lens or TraceLens
        As for :func:`~.tracer.trace`.
    params : SimulationParameters
    unit : int
        Photons per unit of work.
    client : distributed.Client, optional
        Where the units run; ``None``: one after the other in this process.
    on_unit_done : callable, optional
        Called with the index of each unit as it finishes (in finishing order).
    channels : ndarray of shape (C, L) or dict, optional
        As for :func:`~.tracer.trace`.

    Returns
    -------
    TraceResult
        The whole run: bit for bit the same with any client (and without one).
    """
    from .tracer import as_trace_lens

    lens = as_trace_lens(lens, params)  # a small named tuple of arrays to send
    units = photon_units(params.photons, unit)
    t0 = time.perf_counter()
    if client is None:
        parts = []
        for k, r in enumerate(units):
            parts.append(_trace_unit(lens, params, channels, r))
            if on_unit_done is not None:
                on_unit_done(k)
        return combine(parts, time.perf_counter() - t0)
    from distributed import as_completed

    # in a list: a tuple given to scatter is scattered element by element
    remote = client.scatter([lens], broadcast=True)[0]
    futures = [client.submit(_trace_unit, remote, params, channels, r, pure=True)
               for r in units]
    index = {f.key: k for k, f in enumerate(futures)}
    for f in as_completed(futures):
        if on_unit_done is not None:
            on_unit_done(index[f.key])
    parts = client.gather(futures)
    return combine(parts, time.perf_counter() - t0)
