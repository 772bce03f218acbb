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


EXCHANGE = sorted((PKG / "exchange").glob("*.py"))


def _kernel_modules_of(paths):
    """Names of the ``_kernels`` modules that these source files import."""
    found = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module.endswith("_kernels"):
                    found.update(a.name for a in node.names)
                elif "_kernels." in node.module:
                    found.add(node.module.rsplit(".", 1)[1])
    return found


def test_the_fabrication_files_launch_no_parallel_kernel():
    """The demo writes the fabrication files in a thread beside the tracer's parallel
    kernels; numba's workqueue threading layer takes one parallel launch at a time, so
    no kernel the file writers call (nor any kernel those import) may be parallel."""
    import importlib

    from numba.core.registry import CPUDispatcher

    names = _kernel_modules_of(EXCHANGE)
    assert {"mesh_check", "mesh_grid", "numfmt", "triangulate"} <= names
    seen = 0
    for name in sorted(names):
        mod = importlib.import_module(f"anaglyph_caustics._kernels.{name}")
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                seen += 1
                assert not obj.targetoptions.get("parallel"), f"{name}.{attr} is parallel"
    assert seen > 10
    # and the check sees a parallel kernel where there is one
    from anaglyph_caustics._kernels import photon

    assert photon.trace_batch.targetoptions.get("parallel")
