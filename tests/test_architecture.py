"""Layering rules of the package (docs/architecture.md), checked on the source.

The same contract is declared for import-linter in pyproject.toml; this test checks it
without that tool, by reading every import statement of the kernels with ``ast``.
"""

import ast
from pathlib import Path

import pytest

import anaglyph_caustics

PKG = Path(anaglyph_caustics.__file__).parent
KERNELS = sorted((PKG / "_kernels").glob("*.py"))
ALLOWED_TOP = {"__future__", "math", "typing", "numpy", "numba", "cmath"}


def _imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield 0, a.name
        elif isinstance(node, ast.ImportFrom):
            yield node.level, node.module or ""


@pytest.mark.parametrize("path", KERNELS, ids=lambda p: p.name)
def test_kernels_import_only_numerics_and_other_kernels(path):
    for level, name in _imports(path):
        if level == 0:
            assert name.split(".")[0] in ALLOWED_TOP, f"{path.name} imports {name}"
        else:
            # relative imports must stay inside _kernels (level 1 = this package)
            assert level == 1, f"{path.name} reaches up {level} levels to {name!r}"


def test_the_checker_sees_a_forbidden_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from ..design import design\nimport matplotlib\n")
    found = list(_imports(bad))
    assert (2, "design") in found and (0, "matplotlib") in found


def test_there_are_kernels_to_check():
    assert {p.name for p in KERNELS} >= {"prism.py", "relax.py", "photon.py", "hits.py"}
