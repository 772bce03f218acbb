"""Test-wide settings.

Hypothesis runs derandomized by default (profile ``ci``): the property tests draw the
same examples on every run, so a CI run is reproducible and cannot fail on a new random
example that a developer never saw. To search with fresh random examples (and many
more of them), run ``HYPOTHESIS_PROFILE=explore pytest tests``; add what it finds as an
``@example`` regression.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
