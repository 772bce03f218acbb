"""Test tooling: stand-in inputs and an independent renderer for checking the package.

Nothing in the design, fabrication or simulation pipeline imports this subpackage (an
import-linter layer keeps it so); the test suite and the benchmarks use it, and so can
anyone who extends the package and wants the same checks.

* :mod:`anaglyph_caustics.testing.geometry`: seeded synthetic lens geometries
  (``synthetic_geometry``, ``synthetic_row``) with the structure of a built lens, for the
  fabrication writers' tests and benchmark.
* :mod:`anaglyph_caustics.testing.mitsuba`: the cross-check of the photon tracer against
  Mitsuba 3 (``crosscheck``); needs the optional ``mitsuba`` extra
  (``pip install anaglyph-caustics[mitsuba]``), imported only when it runs.

The submodules are imported by name (``from anaglyph_caustics.testing.geometry import
synthetic_geometry``); importing this package loads nothing else.
"""
