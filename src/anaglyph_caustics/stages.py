"""The stage timer of a run: what the command line shows and ``run.json`` records.

:class:`Stages` sits below every layer that times its work (the API, the sweep, the
browser app), so that none of them imports another for it.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator, Sequence

__all__ = ["Stages"]


class Stages:
    """Times the stages of a run and reports them (the progress display of the CLI).

    Parameters
    ----------
    names : sequence of str, optional
        The stages expected, for a progress bar with a known total.
    echo : callable, optional
        Called with one line of text at the start of every stage (``None``: silent).
    bar : bool
        Show one tqdm bar on stderr over all stages.

    Attributes
    ----------
    times : dict
        Wall-clock seconds each finished stage took, in order.
    cpu_times : dict
        CPU seconds of this process (all threads) in each stage; on a busy machine this is
        a steadier figure than the wall clock.

    Stages may run in two threads at once (the fabrication files beside the preview and
    the simulation); their times then overlap, and add up to more than the run's.

    Examples
    --------
    >>> from anaglyph_caustics.stages import Stages
    >>> stages = Stages()
    >>> with stages.stage("design"):
    ...     pass
    >>> list(stages.times)
    ['design']
    """

    def __init__(self, names: Sequence[str] = (), *,
                 echo: Callable[[str], object] | None = None, bar: bool = False) -> None:
        self.names = list(names)
        self.echo = echo
        self.times: dict[str, float] = {}
        self.cpu_times: dict[str, float] = {}
        self._bar = None
        if bar:
            from tqdm import tqdm

            self._bar = tqdm(total=len(self.names) or None, file=sys.stderr, unit="stage",
                             leave=False,
                             bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}]")

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Context manager timing one stage called ``name``."""
        if self._bar is not None:
            self._bar.set_description_str(name)
        elif self.echo is not None:
            self.echo(f"{name} ...")
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0
            self.cpu_times[name] = self.cpu_times.get(name, 0.0) + time.process_time() - c0
            if self._bar is not None:
                self._bar.update(1)

    def close(self) -> None:
        """Close the progress bar, if any."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
