"""Sensitivity of the transport time: object slenderness, friction and each motion limit.

The paper's experiment (0.5 m at +22.5 deg, r = 8 mm, h = 0.2 m, mu = 0.5, the paper's limits)
with one quantity changed at a time:

* ``slenderness``: h / r with h = 0.2 m and r from 4 to 40 mm (h / r = 50 ... 5);
* ``friction``: mu from 0.05 to 1;
* ``<limit>``: each of the six Cartesian limits scaled by 1/4 ... 4.

Each case gives T for ``scurve``, ``paper`` and ``optimal``, the reductions against ``scurve``
and the constraints the optimal plan holds at their bound (from its 1 kHz check), so a reader
sees where a limit stops mattering and tipping takes over. Figure: ``sensitivity.png``.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..check import binding_constraints
from ..model import PAPER_DELTA, Cylinder, Limits, Task
from .table import ResultTable, reduction_pct, run_cases

METHODS = ("scurve", "paper", "optimal")
LIMIT_NAMES = tuple(f.name for f in dataclasses.fields(Limits))
COLUMNS = ["parameter", "value", "h_over_r"] + [f"{m}_{c}" for m in METHODS for c in ("status", "duration", "check")] + [
    "paper_reduction_pct", "optimal_reduction_pct", "optimal_binds"]


def sensitivity_cases(quick: bool) -> list[dict]:
    if quick:
        radii, frictions, scales, limits = (0.008, 0.02), (0.2, 0.5), (0.5, 2.0), ("velocity", "acceleration")
    else:
        radii, frictions, scales, limits = (0.004, 0.006, 0.008, 0.012, 0.02, 0.04), (0.05, 0.1, 0.2, 0.3, 0.5, 1.0), \
            (0.25, 0.5, 1.0, 2.0, 4.0), LIMIT_NAMES
    cases = [{"parameter": "slenderness", "value": r} for r in radii]
    cases += [{"parameter": "friction", "value": mu} for mu in frictions]
    cases += [{"parameter": name, "value": s} for name in limits for s in scales]
    return cases


def task_of(case: dict) -> Task:
    """The paper's experiment with the case's quantity changed (``value``: r [m], mu, or the
    factor on the named limit)."""
    p, v = case["parameter"], case["value"]
    radius = v if p == "slenderness" else 0.008
    friction = v if p == "friction" else 0.5
    limits = Limits()
    if p in LIMIT_NAMES:
        limits = dataclasses.replace(limits, **{p: getattr(limits, p) * v})
    return Task(np.array(PAPER_DELTA), Cylinder(radius, 0.2, friction=friction), limits=limits)


def run_sensitivity(out: str, quick: bool) -> str:
    from .. import plan

    table = ResultTable(os.path.join(out, "sensitivity.csv"), COLUMNS, ["parameter", "value"])

    def one_case(case):
        task = task_of(case)
        row = {**case, "h_over_r": task.body.height / task.body.radius}
        results = {m: plan(task, m) for m in METHODS}
        for m, res in results.items():
            row[f"{m}_status"] = res.status.value
            row[f"{m}_duration"] = res.duration if res.trajectory is not None else None
            row[f"{m}_check"] = None if res.check is None else res.check.passed
        base = row["scurve_duration"]
        for m in ("paper", "optimal"):
            row[f"{m}_reduction_pct"] = reduction_pct(row[f"{m}_duration"], base)
        if results["optimal"].ok:
            row["optimal_binds"] = "; ".join(binding_constraints(results["optimal"].check.metrics, task))
        return row

    run_cases(table, sensitivity_cases(quick), "sensitivity", one_case)
    plot_sensitivity(table.rows(), out)
    return table.path


def plot_sensitivity(rows: list, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = list(dict.fromkeys(r["parameter"] for r in rows))
    if not params:
        return
    ncol = 3
    nrow = -(-len(params) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 3.2 * nrow), squeeze=False)
    for ax, p in zip(axes.flat, params):
        sel = sorted((r for r in rows if r["parameter"] == p), key=lambda r: float(r["value"]))
        x = [float(r["h_over_r"]) if p == "slenderness" else float(r["value"]) for r in sel]
        for m in METHODS:
            y = [float(r[f"{m}_duration"]) if r[f"{m}_duration"] and r[f"{m}_check"] == "True" else np.nan for r in sel]
            ax.plot(x, y, "o-", label=m)
        ax.set_xscale("log")
        ax.set_xlabel({"slenderness": "h / r", "friction": "friction mu"}.get(p, f"{p.replace('_', ' ')} limit factor"))
        ax.set_ylabel("T [s]")
        ax.grid(True, alpha=0.3)
        ax.set_title(p.replace("_", " "), fontsize=10)
    axes.flat[0].legend(fontsize=8)
    for ax in list(axes.flat)[len(params):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "sensitivity.png"), dpi=110)
    plt.close(fig)
