"""anaglyph-caustics: prism lenses whose sunlight caustic is a red/cyan 3-D image.

Implements "Anaglyph Caustics with Motion Parallax" (Lancelle, Martin, Solenthaler,
Gross; Computer Graphics Forum 2016).

What a user holds is a :class:`Lens` (the design and its row outlines); the functions
:func:`design_lens`, :func:`simulate`, :func:`report`, :func:`sweep` and :func:`demo`
are the command line's steps on lens folders (:mod:`anaglyph_caustics.api`). The
parameter classes of every stage are importable from here; the per-pixel design step
itself is :func:`anaglyph_caustics.design.design` (the module keeps its name).

Examples
--------
>>> import anaglyph_caustics as ac
>>> lens = ac.design_lens(example="circle", width=24, out="circle-lens")  # doctest: +SKIP
>>> metrics = ac.Lens.load(lens).simulate(ac.SimulationParameters(photons=10**6))  # doctest: +SKIP
"""

from ._version import __version__
from .api import demo, design_lens, report, simulate, sweep
from .lens import Lens
from .parameters import DesignParameters, Setup

#: Parameter classes imported on first use (their modules pull in more than this one).
_LAZY = {
    "GeometryParameters": "geometry.parameters",
    "FabricationParameters": "exchange.layout",
    "FabricationProcess": "process",
    "PostprocessParameters": "postprocess",
    "SimulationParameters": "simulation.parameters",
    "RefineParameters": "refine",
    "StereoParameters": "stereo",
    "SceneParameters": "scene",
    "Camera": "scene",
}

__all__ = ["Lens", "design_lens", "simulate", "report", "sweep", "demo", "Setup",
           "DesignParameters", *_LAZY, "__version__"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
