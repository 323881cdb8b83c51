r"""The theoretical efficiency map (the paper's Fig. "theoretical efficiency"), ours beside it.

Time reduction against ``scurve``, 100 (1 - T / T_scurve) [%], over a grid of horizontal (x)
and vertical (z) displacements of the object's base centre, r = 8 mm, h = 0.2 m:

* suite ``efficiency_map``: the tray-level planners ``paper``, ``optimal`` and (benchmarks
  only) ``paper-as-printed``, 7 x 7 points from 5 cm to 1 m and from -0.5 to +0.5 m;
* suite ``robot_map``: ``optimal --robot panda`` from the ready configuration, with the
  tray-level optimum of the same task beside it and the constraints that bind; a coarser grid
  (4 x 5 points up to 0.5 m), since one robot plan takes 10 s to minutes.

A plan that fails the independent check is blank in the heatmaps.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..check import binding_constraints
from ..model import Cylinder, Task
from .table import ResultTable, change_pct, reduction_pct, run_cases

MAP_METHODS = ("paper", "optimal", "paper-as-printed")


def map_grid(quick: bool):
    """(dx, dz) displacements [m] of the tray-level efficiency map."""
    if quick:
        xs, zs = (0.2, 0.5), (-0.2, 0.2)
    else:
        xs, zs = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0), (-0.5, -0.3, -0.1, 0.0, 0.1, 0.3, 0.5)
    return [(x, z) for z in zs for x in xs]


def robot_grid(quick: bool):
    """(dx, dz) displacements [m] of the robot map (from the Panda's ready configuration)."""
    if quick:
        return [(0.2, 0.0)]
    xs, zs = (0.1, 0.2, 0.3, 0.5), (-0.3, -0.1, 0.0, 0.1, 0.3)
    return [(x, z) for z in zs for x in xs]


def plan_columns(res, name: str) -> dict:
    """The columns ``<name>_status, _duration, _check, _max_cop_ratio, _time`` of one plan."""
    m = res.check.metrics if res.check is not None else {}
    return {
        f"{name}_status": res.status.value,
        f"{name}_duration": res.duration if res.trajectory is not None else None,
        f"{name}_check": None if res.check is None else res.check.passed,
        f"{name}_max_cop_ratio": m.get("max_cop_ratio"),
        f"{name}_time": res.solve_time,
    }


def run_efficiency_map(out: str, quick: bool, radius: float = 0.008, height: float = 0.2) -> str:
    from .. import plan

    cols = ["dx", "dz", "radius", "scurve_duration"]
    for m in MAP_METHODS:
        cols += [f"{m}_status", f"{m}_duration", f"{m}_check", f"{m}_max_cop_ratio", f"{m}_time", f"{m}_reduction_pct"]
    table = ResultTable(os.path.join(out, "efficiency_map.csv"), cols, ["dx", "dz", "radius"])

    def one_case(case):
        task = Task(np.array([case["dx"], 0.0, case["dz"]]), Cylinder(radius, height))
        row = dict(case)
        base = plan(task, "scurve")
        row["scurve_duration"] = base.duration
        for m in MAP_METHODS:
            cells = plan_columns(plan(task, m), m)
            row.update(cells)
            row[f"{m}_reduction_pct"] = reduction_pct(cells[f"{m}_duration"], base.duration)
        return row

    run_cases(table, [{"dx": x, "dz": z, "radius": radius} for x, z in map_grid(quick)], "efficiency map", one_case)
    plot_map(table.rows(), MAP_METHODS, out, "efficiency_map")
    return table.path


ROBOT_COLUMNS = ["dx", "dz", "radius", "scurve_duration", "optimal_duration", "optimal_reduction_pct",
                 "robot_status", "robot_duration", "robot_check", "robot_max_cop_ratio", "robot_time",
                 "robot_reduction_pct", "robot_over_tray_pct", "robot_binds", "robot_message",
                 # the robot plan with the tray kept level (tilt=False), and how much shorter tilting
                 # makes the robot's plan than that
                 "robot_level_status", "robot_level_duration", "robot_level_check", "robot_level_max_cop_ratio",
                 "robot_level_time", "robot_tilt_gain_pct"]


def run_robot_map(out: str, quick: bool, radius: float = 0.008, height: float = 0.2) -> str:
    from .. import plan

    table = ResultTable(os.path.join(out, "robot_map.csv"), ROBOT_COLUMNS, ["dx", "dz", "radius"])

    def one_case(case):
        task = Task(np.array([case["dx"], 0.0, case["dz"]]), Cylinder(radius, height))
        base, tray = plan(task, "scurve"), plan(task, "optimal")
        t0 = time.perf_counter()
        res = plan(task, "optimal", robot="panda", compile=False)  # times comparable whatever the cache holds
        row = {**case, "scurve_duration": base.duration, "optimal_duration": tray.duration,
               "optimal_reduction_pct": reduction_pct(tray.duration, base.duration),
               **plan_columns(res, "robot"), "robot_time": time.perf_counter() - t0, "robot_message": res.message}
        if res.ok:
            row["robot_reduction_pct"] = reduction_pct(res.duration, base.duration)
            row["robot_over_tray_pct"] = change_pct(res.duration, tray.duration)
            row["robot_binds"] = "; ".join(binding_constraints(res.check.metrics, task))
        if res.status.value != "infeasible":  # (an unreachable line is unreachable with a level tray too)
            level = plan(task, "optimal", robot="panda", compile=False, tilt=False)
            row.update(plan_columns(level, "robot_level"))
            if res.ok and level.ok:
                row["robot_tilt_gain_pct"] = reduction_pct(res.duration, level.duration)
        return row

    run_cases(table, [{"dx": x, "dz": z, "radius": radius} for x, z in robot_grid(quick)], "robot map", one_case)
    plot_map(table.rows(), ("robot",), out, "efficiency_map", title={"robot": "optimal --robot panda"})
    return table.path


def plot_map(rows: list, methods, out: str, prefix: str, title: dict | None = None) -> None:
    """One heatmap ``<prefix>_<method>.png`` per method of the ``<method>_reduction_pct`` column."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return
    xs = sorted({float(r["dx"]) for r in rows})
    zs = sorted({float(r["dz"]) for r in rows})
    for m in methods:
        Z = np.full((len(zs), len(xs)), np.nan)
        for r in rows:
            v = r.get(f"{m}_reduction_pct")
            if v not in (None, "") and r.get(f"{m}_check") == "True":
                Z[zs.index(float(r["dz"])), xs.index(float(r["dx"]))] = float(v)
        fig, ax = plt.subplots(figsize=(6, 4.5))
        im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis",
                       extent=(-0.5, len(xs) - 0.5, -0.5, len(zs) - 0.5))
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(zs)), [f"{z:g}" for z in zs])
        ax.set_xlabel("horizontal displacement x [m]")
        ax.set_ylabel("vertical displacement z [m]")
        name = (title or {}).get(m, m)
        ax.set_title(f"time reduction of {name} against scurve [%]\n(blank: no plan or plan failed the check)")
        for (iz, ix), v in np.ndenumerate(Z):
            if np.isfinite(v):
                ax.text(ix, iz, f"{v:.0f}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"{prefix}_{m}.png"), dpi=110)
        plt.close(fig)
