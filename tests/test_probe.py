"""The machine probe of the benchmarks (:mod:`toptray.bench.probe`)."""

import math

import numpy as np

from toptray.bench.probe import PROBE_INPUTS, PROBE_STEPS, _probe_function, machine_probe


def test_the_probe_computes_its_chain():
    """The probe's function is the chain its docstring states, recomputed here in numpy (so the
    workload is what it claims, and CasADi did not fold it away)."""
    fn, x = _probe_function()
    perm = [(7 * i + 3) % PROBE_INPUTS for i in range(PROBE_INPUTS)]
    assert sorted(perm) == list(range(PROBE_INPUTS))
    y = np.array(x, dtype=float)
    for _ in range(PROBE_STEPS):
        y = np.sin(y[perm]) * 0.5 + y * 0.25
    # the same operations in the same order; 1e-12 allows libm's sin to differ in the last bit
    np.testing.assert_allclose(np.array(fn(x)).ravel(), y, rtol=0, atol=1e-12)
    # 4 operations per input and step (CasADi also counts its input and output instructions)
    assert fn.n_instructions() >= 4 * PROBE_INPUTS * PROBE_STEPS


def test_the_probe_is_a_positive_time_in_milliseconds():
    t = machine_probe(repeats=3)
    assert math.isfinite(t) and t > 0
