"""Photon-traced simulation of a lens's caustic (paper §5, issue 4).

:func:`~anaglyph_caustics.simulation.tracer.trace` traces sunlight through a
:class:`~anaglyph_caustics.geometry_types.LensGeometry` and bins it on one or more
screens; :class:`SimulationParameters` holds its settings and
:mod:`~anaglyph_caustics.simulation.spectra` the sun, observer and filter spectra.
"""

from .parameters import SimulationParameters

__all__ = ["SimulationParameters"]
