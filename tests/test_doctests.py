"""The Examples sections of the public API run as written (doctest).

Every public function of the top-level API (``anaglyph_caustics.__all__`` and
``anaglyph_caustics.api``) carries a numpydoc Examples section on a small lens (16 px
wide, 20 000 photons), so that a reader can paste it and get what it shows.
"""

from __future__ import annotations

import doctest
import importlib
import inspect

import pytest

import anaglyph_caustics
from anaglyph_caustics import api

#: The modules whose Examples sections are run.
MODULES = [
    "anaglyph_caustics.api",
    "anaglyph_caustics.lens",
    "anaglyph_caustics.stages",
    "anaglyph_caustics.design",
    "anaglyph_caustics._stats",
    "anaglyph_caustics._choices",
    "anaglyph_caustics.process",
    # the parameter classes the package exports
    "anaglyph_caustics.parameters",
    "anaglyph_caustics.scene",
    "anaglyph_caustics.stereo",
    "anaglyph_caustics.refine",
    "anaglyph_caustics.postprocess",
    "anaglyph_caustics.exchange.layout",
    "anaglyph_caustics.geometry.parameters",
    "anaglyph_caustics.simulation.parameters",
    # closed forms with their values
    "anaglyph_caustics.simulation.screen",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples_run_as_written(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an example that writes a relative path writes here
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # tempfile.mkdtemp() in the examples
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name) if t.examples]
    assert tests, f"{name} has no examples"
    for t in tests:
        runner.run(t)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
    assert result.attempted >= len(tests)


def _public_functions():
    names = set(anaglyph_caustics.__all__) | set(api.__all__)
    for n in sorted(names):
        obj = getattr(api, n) if hasattr(api, n) else getattr(anaglyph_caustics, n)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield n, obj


@pytest.mark.parametrize(("name", "obj"), list(_public_functions()))
def test_every_public_function_has_an_example(name, obj):
    doc = inspect.getdoc(obj) or ""
    assert "Examples\n--------" in doc and ">>>" in doc, f"{name} has no Examples section"
    finder = doctest.DocTestFinder(exclude_empty=True)
    examples = [ex for t in finder.find(obj, name) for ex in t.examples]
    skipped = [ex for ex in examples if ex.options.get(doctest.SKIP)]
    assert examples and not skipped, f"{name}: its examples must run (no +SKIP)"


@pytest.mark.parametrize(("name", "obj"), list(_public_functions()))
def test_every_public_function_is_annotated(name, obj):
    funcs = [obj] if inspect.isfunction(obj) else [
        f for k, f in vars(obj).items()
        if inspect.isfunction(f) and (not k.startswith("_") or k == "__init__")]
    for f in funcs:
        sig = inspect.signature(f)
        missing = [p.name for p in sig.parameters.values()
                   if p.name not in ("self", "cls") and p.annotation is inspect.Parameter.empty]
        assert not missing, f"{name}.{f.__name__}: parameters without a type: {missing}"
        assert sig.return_annotation is not inspect.Signature.empty, (
            f"{name}.{f.__name__} has no return type")
