"""The kernels run as plain Python with ``NUMBA_DISABLE_JIT=1`` (for coverage and debuggers)."""

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, pathlib, sys, tempfile, warnings
warnings.simplefilter("ignore")  # the random streams' uint64 arithmetic wraps on purpose
from anaglyph_caustics import api
from anaglyph_caustics.simulation import SimulationParameters
d = pathlib.Path(tempfile.mkdtemp()) / "lens"
api.design_lens(example="circle", width=8, out=d, formats=())
m = api.simulate(d, SimulationParameters(photons=2000, seed=1, screen_distances=(0.2,)))
print(json.dumps({"throughput": m["light_throughput"]}))
"""


def _run(disable_jit):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if disable_jit else "0")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_the_pipeline_runs_without_jit_and_agrees_with_the_compiled_kernels():
    plain, compiled = _run(True), _run(False)
    # the same photons, the same random streams: the same fates up to fastmath rounding
    assert abs(plain["throughput"] - compiled["throughput"]) <= 0.005
    assert 0.1 < plain["throughput"] < 0.5
