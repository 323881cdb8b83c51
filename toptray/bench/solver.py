"""Solver benchmark: solve time and T* against the mesh size, IPOPT against fatrop, warm
against cold start, on the paper's experiment (0.5 m at +22.5 deg, r = 8 mm, h = 0.2 m).

For every mesh size N (intervals per acceleration / deceleration phase) and variant
(IPOPT or fatrop; warm start from the ``paper`` plan or cold from a straight-line guess) the
plan is repeated and the medians are written: ``nlp_time`` (the solver's wall time summed over
the tightening rounds), ``plan_time`` (the whole ``plan()`` call: warm-start plan, NLP, 1 kHz
checks, trajectory), iterations, T*, and ``ratio_vs_cold`` = nlp_time / nlp_time of the cold
IPOPT solve of the same N in the same run (so the ratio is never taken across machines or
runs). The NLP is built before timing (building is a one-off per problem shape). The full run
adds the robot-level plan (``--robot panda``, N = 6) with its NLP size.
"""

from __future__ import annotations

import os
import statistics
import time

from ..model import paper_task
from .table import ResultTable, fmt, progress

VARIANTS = (("ipopt", "cold"), ("ipopt", "paper"), ("fatrop", "cold"), ("fatrop", "paper"))
COLUMNS = ["level", "N", "solver", "start", "repeats", "status", "duration", "check", "iterations", "n_variables",
           "nlp_time", "plan_time", "ratio_vs_cold", "run"]


def solver_cases(quick: bool):
    Ns = (15,) if quick else (6, 10, 15, 20, 30)
    cases = [{"level": "tray", "N": N, "solver": s, "start": w} for N in Ns for s, w in VARIANTS]
    if not quick:
        cases.append({"level": "robot", "N": 6, "solver": "ipopt", "start": "tray-level"})
    return cases


def median_time(fn, repeats: int) -> float:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls, after one untimed call (imports,
    caches)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def timed_plans(task, repeats: int, **opts):
    """(last result, median NLP time [s], median whole-plan time [s]) of ``repeats`` optimal plans."""
    return interleaved_plans(task, {None: opts}, repeats)[None]


def interleaved_plans(task, variants: dict, repeats: int) -> dict:
    """{name: (last result, median NLP time [s], median whole-plan time [s])} of ``repeats``
    optimal plans of ``task`` per variant (``variants``: name -> options of ``plan``), made in
    turn, one plan of each variant after the other, so that a drift of the machine's speed
    (up to a factor of 2 within a run on a shared 2-vCPU machine) weighs on every variant
    alike and the ratios of the medians stay fair. The NLP time is the solver's wall time
    summed over the plan's rounds."""
    from .. import plan

    times = {name: ([], []) for name in variants}
    last = {}
    for _ in range(repeats):
        for name, opts in variants.items():
            t0 = time.perf_counter()
            res = plan(task, "optimal", **opts)
            total = time.perf_counter() - t0
            nlp = sum(r["solve_time"] for r in res.info.get("rounds", [])) if res.info else float("nan")
            times[name][0].append(nlp)
            times[name][1].append(total)
            last[name] = res
    return {name: (last[name], statistics.median(nlp), statistics.median(total)) for name, (nlp, total) in times.items()}


def run_solver(out: str, quick: bool) -> str:
    from ..ocp import get_ocp
    from ..planners.optimal import FREE_MIDDLE_INTERVALS

    table = ResultTable(os.path.join(out, "solver.csv"), COLUMNS, ["level", "N", "solver", "start"])
    run_id = time.strftime("%Y%m%dT%H%M%S")
    cases = solver_cases(quick)
    done = table.done()
    cold = {}  # N -> median NLP time of cold IPOPT in this run
    for r in table.rows():  # a resumed run keeps the ratio of the run that measured it
        if r["level"] == "tray" and r["solver"] == "ipopt" and r["start"] == "cold":
            cold[(r["N"], r["run"])] = float(r["nlp_time"])
    progress(len(done & {tuple(fmt(c[k]) for k in table.key) for c in cases}), len(cases), "solver")
    task = paper_task()
    for i, case in enumerate(cases):
        key = tuple(fmt(case[k]) for k in table.key)
        if key in done:
            continue
        repeats = 1 if quick else 3
        if case["level"] == "robot":
            from .. import plan

            # CasADi's evaluation of the stage derivatives (compile=False), whatever the cache holds
            plan(task, "optimal", robot="panda", max_rounds=0, compile=False)  # build the NLP outside the timing
            res, t_nlp, t_plan = timed_plans(task, repeats, robot="panda", compile=False)
        else:
            for middle in (1, FREE_MIDDLE_INTERVALS):  # build both NLP shapes outside the timing
                get_ocp(case["N"], 2, case["solver"], (), "sx", middle)
            # CasADi's evaluation of the NLP (compile=False), as the robot rows, whatever the cache holds
            opts = {"N": case["N"], "solver": case["solver"], "warm_start": case["start"], "refine": False,
                    "compile": False}
            res, t_nlp, t_plan = timed_plans(task, repeats, **opts)
        if case["level"] == "tray" and case["solver"] == "ipopt" and case["start"] == "cold":
            cold[(fmt(case["N"]), run_id)] = t_nlp
        ref = cold.get((fmt(case["N"]), run_id)) if case["level"] == "tray" else None
        info = res.info or {}
        table.append({**case, "repeats": repeats, "status": res.status.value,
                      "duration": res.duration if res.trajectory is not None else None,
                      "check": None if res.check is None else res.check.passed,
                      "iterations": info.get("iterations"), "n_variables": info.get("n_variables"),
                      "nlp_time": t_nlp, "plan_time": t_plan, "ratio_vs_cold": None if ref is None else t_nlp / ref,
                      "run": run_id})
        progress(i + 1, len(cases), "solver")
    plot_solver(table.rows(), out)
    return table.path


def plot_solver(rows: list, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tray = [r for r in rows if r["level"] == "tray" and r["duration"]]
    if not tray:
        return
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for s, w in VARIANTS:
        pts = sorted((int(r["N"]), float(r["nlp_time"]), float(r["duration"])) for r in tray
                     if r["solver"] == s and r["start"] == w)
        if pts:
            N, t, d = zip(*pts)
            a1.plot(N, t, "o-", label=f"{s}, {w}")
            a2.plot(N, d, "o-", label=f"{s}, {w}")
    a1.set_yscale("log")
    a1.set_xlabel("mesh size N (intervals per phase)")
    a1.set_ylabel("median NLP time [s]")
    a1.set_title("solve time, paper's experiment")
    a2.set_xlabel("mesh size N (intervals per phase)")
    a2.set_ylabel("T* [s]")
    a2.set_title("optimal transport time against the mesh")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "solver.png"), dpi=110)
    plt.close(fig)
