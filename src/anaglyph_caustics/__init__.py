"""anaglyph-caustics: prism lenses whose sunlight caustic is a red/cyan 3-D image.

Implements "Anaglyph Caustics with Motion Parallax" (Lancelle, Martin, Solenthaler,
Gross; Computer Graphics Forum 2016).
"""

from ._version import __version__
from .api import demo, design_lens, simulate, sweep

__all__ = ["design_lens", "simulate", "sweep", "demo", "__version__"]
