"""Numba kernels: floats and arrays in, floats and arrays out.

Nothing here opens files, knows about dataclasses or plots; an import-linter contract in
``pyproject.toml`` forbids these modules from importing the higher layers.
"""
