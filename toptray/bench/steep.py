"""Steep lines: the default ``optimal`` plan against its start chain without the cold start.

On lines steep to the horizontal the ``paper`` start's optimum is often a slower local one than
the ``cold`` start's, so the default plan also solves the cold start there
(:data:`toptray.planners.optimal.STEEP_LINES`). This suite measures that rule: over elevations
from 0 to 89 deg, up and down, and a few objects, it plans each task three ways,

* ``default``: ``plan(task, "optimal")``;
* ``paper_chain``: the same without the steep-line cold start (``steep_cold_start=False``: the
  paper start, then the S-curve starts where its optimum is slower than the analytic plans);
* ``cold``: ``warm_start="cold"`` alone,

and records T* [s], the status, the plan time [s] and T* of ``default`` and ``cold`` against
``paper_chain`` [%]. Figure ``steep_lines.png``: the mean of those two ratios per elevation.
All three keep the middle interval a true cruise (``free_middle=False``): the rule chooses
between starts, and the free-middle re-solve that follows in a default plan would add a
scatter of its own (local optima of up to a few 0.01 %: the quick case at -80 deg, re-solved
with the middle free after each chain, ended 0.036 % slower after the default chain).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..model import Cylinder, Task
from ..planners.optimal import steep_line
from .table import ResultTable, change_pct, run_cases

VARIANTS = {"default": {"free_middle": False}, "paper_chain": {"steep_cold_start": False, "free_middle": False},
            "cold": {"warm_start": "cold", "free_middle": False}}
#: (radius [m], height [m], line length [m]) of the objects and lines
OBJECTS = ((0.004, 0.2, 0.4), (0.006, 0.25, 0.4), (0.009, 0.2, 0.4), (0.006, 0.2, 0.8), (0.003, 0.2, 0.5),
           (0.008, 0.2, 0.5))
ELEVATIONS = (0, 15, 30, 40, 50, 55, 60, 65, 70, 74, 77, 80, 83, 86, 89)
COLUMNS = (["elevation_deg", "radius", "height", "distance", "steep"]
           + [f"{v}_{c}" for v in VARIANTS for c in ("status", "duration", "time")]
           + ["default_vs_paper_chain_pct", "cold_vs_paper_chain_pct"])


def steep_cases(quick: bool) -> list[dict]:
    if quick:
        elevations, objects = (-80, 30), OBJECTS[2:3]
    else:
        elevations, objects = sorted({s * e for e in ELEVATIONS for s in (1, -1)}), OBJECTS
    return [{"elevation_deg": el, "radius": r, "height": h, "distance": d} for el in elevations for r, h, d in objects]


def task_of(case: dict) -> Task:
    """A line of ``distance`` [m] in the x-z plane at ``elevation_deg``, the cylinder (r, h)."""
    e = math.radians(case["elevation_deg"])
    d = case["distance"]
    return Task(np.array([d * math.cos(e), 0.0, d * math.sin(e)]), Cylinder(case["radius"], case["height"]))


def run_steep(out: str, quick: bool) -> str:
    from .. import Status, plan

    table = ResultTable(os.path.join(out, "steep_lines.csv"), COLUMNS, ["elevation_deg", "radius", "height", "distance"])

    def one_case(case):
        task = task_of(case)
        row = {**case, "steep": steep_line(task)}
        for name, options in VARIANTS.items():
            res = plan(task, "optimal", **options)
            row[f"{name}_status"] = res.status.value
            row[f"{name}_duration"] = res.duration if res.status is Status.OPTIMAL else None
            row[f"{name}_time"] = res.solve_time
        base = row["paper_chain_duration"]
        for name in ("default", "cold"):
            row[f"{name}_vs_paper_chain_pct"] = change_pct(row[f"{name}_duration"], base)
        return row

    run_cases(table, steep_cases(quick), "steep_lines", one_case)
    plot_steep(table.rows(), out)
    return table.path


def plot_steep(rows: list, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    els = sorted({float(r["elevation_deg"]) for r in rows})
    if not els:
        return
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name in ("default", "cold"):
        col = f"{name}_vs_paper_chain_pct"
        means = []
        for el in els:
            vals = [float(r[col]) for r in rows if float(r["elevation_deg"]) == el and r[col] not in ("", None)]
            means.append(np.mean(vals) if vals else np.nan)
        ax.plot(els, means, "o-", label=name)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("line elevation [deg]")
    ax.set_ylabel("T* against the paper chain [%] (mean)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "steep_lines.png"), dpi=110)
    plt.close(fig)
