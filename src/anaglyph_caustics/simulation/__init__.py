"""Photon-traced simulation of a lens's caustic (paper §5).

:func:`~anaglyph_caustics.simulation.tracer.trace` traces sunlight through a
:class:`~anaglyph_caustics.geometry_types.LensGeometry` and bins it on one or more
screens; :class:`SimulationParameters` holds its settings and
:mod:`~anaglyph_caustics.simulation.spectra` the sun, observer and filter spectra.
``simulate(lens_dir, params=None, *, progress=False)`` (from
:mod:`~anaglyph_caustics.simulation.run`, loaded on first use) writes a lens folder's
``simulation/`` outputs.
"""

from .parameters import SimulationParameters

__all__ = ["SimulationParameters", "simulate"]


def __getattr__(name):
    if name == "simulate":
        from .run import simulate

        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
