"""Test-wide settings.

Hypothesis runs derandomized by default (profile ``ci``): the property tests draw the
same examples on every run, so a CI run is reproducible and cannot fail on a new random
example that a developer never saw. To search with fresh random examples (and many
more of them), run ``HYPOTHESIS_PROFILE=explore pytest tests``; add what it finds as an
``@example`` regression.
"""

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


class _InTheCallersThread:
    """Stand-in for ``concurrent.futures.ThreadPoolExecutor``: each job runs at once."""

    def __init__(self, max_workers=None, *args, **kwargs):
        pass

    def submit(self, fn, *args, **kwargs):
        from concurrent.futures import Future

        f = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller, as a pool does
            f.set_exception(exc)
        return f

    def map(self, fn, *iterables):
        return map(fn, *iterables)

    def shutdown(self, wait=True, **kwargs):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()


@pytest.fixture()
def one_thread(monkeypatch):
    """Run the code under test without threads: every thread pool does its jobs in turn."""
    import concurrent.futures

    monkeypatch.setattr(concurrent.futures, "ThreadPoolExecutor", _InTheCallersThread)
