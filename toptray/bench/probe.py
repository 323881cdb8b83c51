"""How fast the machine ran during a benchmark: a fixed reference computation, timed.

The benchmarks' machine (a shared VM with 2 vCPUs) changes speed by a factor of 2-2.5 for
seconds to minutes at a time, with nothing else of ours running on it. Measured on 2026-12-17,
a probe and a timing of the compiled robot Hessian's node part (22 evaluations) every 2 s or
so, 70 pairs in two runs: the Hessian part took either 1.30-1.54 ms (20 pairs) or 2.5-4.0 ms
(49; one took 1.95 ms), the state switching every few seconds; the probe read 0.78-0.86 ms
with the first in 16 of the 20 pairs, 0.97-1.32 ms with the second in all 49 (so a probe above
about 0.95 ms marks the slow state; straight-line compiled code suffers most, CasADi's virtual
machine, a small loop, less). The benchmarks interleave their variants so that their ratios
stay fair (:func:`toptray.bench.solver.interleaved_plans`), but an absolute time such as a
solve-time target can only be read with the machine's speed at the time. :func:`machine_probe`
times a fixed, deterministic CPU-bound workload (one evaluation of an SX function of about 200k
scalar operations in CasADi's virtual machine, the kind of code the tray-level NLP evaluates)
so that a benchmark can print it next to its times: the same probe value means the same
machine speed, on this machine.
"""

from __future__ import annotations

import functools
import statistics
import time

#: inputs of the probe's function, and the steps of its chain: each step is 4 operations per
#: input (a sine, two multiplications, an addition), 200k operations in all
PROBE_INPUTS = 50
PROBE_STEPS = 1000


@functools.lru_cache(maxsize=1)
def _probe_function():
    """The probe's SX function and a fixed input: PROBE_STEPS steps y <- sin(y[perm]) / 2 + y / 4
    over PROBE_INPUTS inputs, the permutation mixing them (so CasADi cannot fold the chain)."""
    import casadi as ca
    import numpy as np

    x = ca.SX.sym("x", PROBE_INPUTS)
    perm = [(7 * i + 3) % PROBE_INPUTS for i in range(PROBE_INPUTS)]  # 7 and 50 coprime: a permutation
    y = x
    for _ in range(PROBE_STEPS):
        y = ca.sin(y[perm]) * 0.5 + y * 0.25
    fn = ca.Function("machine_probe", [x], [y])
    return fn, np.linspace(0.1, 1.0, PROBE_INPUTS)


def machine_probe(repeats: int = 21) -> float:
    """Median wall time [ms] of one evaluation of the probe's function over ``repeats``
    evaluations (after one untimed); about 0.8-1.3 ms on the benchmarks' machine, and 0.5 s to
    build the function the first time."""
    fn, x = _probe_function()
    fn(x)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)
