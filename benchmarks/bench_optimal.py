"""The time-optimal planner: solve times, mesh convergence and the paper's comparisons.

    python benchmarks/bench_optimal.py [--repeats N] [--quick]

1. Solve time of the paper's experiment (0.5 m at +22.5 deg, r = 8 mm): IPOPT warm-started from
   the paper plan, with CasADi's evaluation of the NLP and with its stage functions compiled
   (``compile=True``; the same iterates; skipped without a C compiler), with IPOPT's default
   linear solver (toptray's LDLT where a C compiler builds it, :mod:`toptray.linear_solver`)
   and, compiled, with MUMPS (``linear_solver="mumps"``), each as the default
   plan (the true-cruise optimum re-solved with the middle free) and with the middle kept a
   true cruise (``free_middle=False``, ``--true-cruise``), IPOPT cold (with CasADi's evaluation
   and compiled: the default where a C compiler works, ``compile=None``), fatrop warm; medians
   over repeats (the variants' plans made in turn), ratio against the cold IPOPT solve measured
   in the same run. "NLP" is the solver's wall time summed over all solves; "plan" adds the
   warm-start plan, the 1 kHz checks and the trajectory. The machine probe
   (:mod:`toptray.bench.probe`) before and after says how fast the machine ran meanwhile.
2. T* against the mesh size N (intervals per acceleration/deceleration phase), with the middle
   free (default) and a true cruise.
3. The paper's figures: optimal at r = 4 mm against scurve at r = 3 mm (paper: 47.2 % for its
   planner), and optimal against scurve at r = 8 mm (paper: up to 25 %).
"""

from __future__ import annotations

import argparse
import sys

from toptray import paper_task, plan
from toptray.bench.probe import machine_probe
from toptray.bench.solver import interleaved_plans
from toptray.compiled import CompileError
from toptray.ocp import get_ocp
from toptray.planners.optimal import FREE_MIDDLE_INTERVALS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="fewer repeats and mesh sizes")
    args = ap.parse_args(argv)
    reps = 1 if args.quick else args.repeats
    task = paper_task()
    for solver in ("ipopt", "fatrop"):  # build both NLP shapes once (not timed)
        for middle in (1, FREE_MIDDLE_INTERVALS):
            get_ocp(15, 2, solver, (), "sx", middle)
    rows = [("ipopt cold", dict(warm_start="cold", compile=False)), ("ipopt warm (paper)", dict(compile=False)),
            ("  true cruise", dict(compile=False, free_middle=False))]
    try:
        for middle in (1, FREE_MIDDLE_INTERVALS):  # compiled into the cache once (about 2.5 s), not timed
            for linear_solver in ("auto", "mumps"):
                get_ocp(15, 2, "ipopt", (), "compiled", middle, linear_solver)
        rows += [("ipopt cold, compiled", dict(warm_start="cold", compile=True)),
                 ("ipopt warm, compiled", dict(compile=True)), ("  true cruise", dict(compile=True, free_middle=False)),
                 ("  compiled, MUMPS", dict(compile=True, linear_solver="mumps")),
                 ("  true cruise, MUMPS", dict(compile=True, free_middle=False, linear_solver="mumps"))]
    except CompileError as exc:
        print(f"(no compiled rows: {exc})")
    rows.append(("fatrop warm (paper)", dict(solver="fatrop", compile=False)))
    # (the names of the plans, unique: a row's label may repeat)
    keyed = [(f"{i}:{name}", opts) for i, (name, opts) in enumerate(rows)]

    print(f"1. solve time, paper experiment, N = 15 (median of {reps})")
    cold = None
    print(f"   {'variant':22s} {'NLP s':>8s} {'plan s':>8s} {'vs cold':>8s} {'iters':>6s} {'ms/it':>6s} {'vars':>5s}  T* [s]  status")
    probe_before = machine_probe()
    timed = interleaved_plans(task, dict(keyed), reps)  # (the variants in turn: a drift of the machine weighs on all)
    probe_after = machine_probe()
    for (key, _), (name, _) in zip(keyed, rows):
        res, t_nlp, t_tot = timed[key]
        cold = t_nlp if cold is None else cold
        its = res.info["iterations"]
        middle = "free" if res.info.get("middle", {}).get("free") else "true cruise"
        print(f"   {name:22s} {t_nlp:8.3f} {t_tot:8.3f} {t_nlp / cold:8.2f} {its:6d} {1e3 * t_nlp / max(its, 1):6.1f} "
              f"{res.info['n_variables']:5d}  {res.duration:.5f} {res.status.value} (middle: {middle}; "
              f"linear solver: {res.info.get('linear_solver') or 'its own'})")
    print("   (ms/it: the NLP time over all solves divided by their iterations, fixed costs per solve included;\n"
          "    the 50 ms target at this cost would need at most 50 / (ms/it) iterations in all)")
    print(f"   machine probe {probe_before:.2f} ms before, {probe_after:.2f} ms after these plans "
          "(toptray.bench.probe: the same value, the same machine speed)")

    print("\n2. mesh convergence (IPOPT, warm)")
    Ns = (6, 10, 15) if args.quick else (6, 10, 15, 20, 30, 40)
    for N in Ns:
        res = plan(task, "optimal", N=N, refine=False)
        true = plan(task, "optimal", N=N, refine=False, free_middle=False)
        print(f"   N = {N:3d}: T* = {res.duration:.5f} s  ({res.info['iterations']} iterations, max |CoP|/r "
              f"{res.check.metrics['max_cop_ratio']:.6f}; middle {'free' if res.info['middle']['free'] else 'a true cruise'});"
              f" true cruise {true.duration:.5f} s ({true.info['iterations']} iterations)")

    print("\n3. the paper's comparisons (0.5 m at +22.5 deg, h = 0.2 m)")
    s3 = plan(paper_task(radius=0.003), "scurve")
    for r in (0.004,):
        o = plan(paper_task(radius=r), "optimal")
        p = plan(paper_task(radius=r), "paper")
        print(f"   scurve r = 3 mm {s3.duration:.4f} s; paper r = 4 mm {p.duration:.4f} s ({100 * (1 - p.duration / s3.duration):.1f} %); "
              f"optimal r = 4 mm {o.duration:.4f} s ({100 * (1 - o.duration / s3.duration):.1f} %)   [paper reports 47.2 %]")
    s8, p8, o8 = (plan(paper_task(), m) for m in ("scurve", "paper", "optimal"))
    print(f"   r = 8 mm: scurve {s8.duration:.4f} s, paper {p8.duration:.4f} s ({100 * (1 - p8.duration / s8.duration):.1f} %), "
          f"optimal {o8.duration:.4f} s ({100 * (1 - o8.duration / s8.duration):.1f} %)   [paper: up to 25 %]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
