"""The package version, kept in one place.

hatchling reads it from here when it builds the package (``[tool.hatch.version]`` in
pyproject.toml), and modules that record the version import it from here rather than from
the package ``__init__``, which imports the whole pipeline.
"""

__version__ = "0.1.0"
