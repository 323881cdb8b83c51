"""The paper's experiment (0.5 m at +22.5 deg, h = 0.2 m), every planner, with MuJoCo verdicts.

``scurve`` at r = 3 mm against the tilting planners at r = 4 mm (the paper reports 47.2 % for
its planner), and every planner at the object's true r = 8 mm against ``scurve`` there. Each
plan is replayed in MuJoCo (when installed; not in ``--quick``) with the object as a free body.
"""

from __future__ import annotations

import os

import numpy as np

from ..model import PAPER_DELTA, Cylinder, Task
from .table import ResultTable, progress

TILTING = ("paper", "optimal", "paper-as-printed")


def experiment_cases():
    """(case name, radius [m], method, name of the case it is compared with)."""
    cases = [("r3_scurve", 0.003, "scurve", None)]
    cases += [(f"r4_{m}", 0.004, m, "r3_scurve") for m in TILTING]
    cases.append(("r8_scurve", 0.008, "scurve", None))
    cases += [(f"r8_{m}", 0.008, m, "r8_scurve") for m in TILTING]
    return cases


def run_experiment(out: str, quick: bool) -> str:
    from .. import plan

    cols = ["case", "radius", "method", "status", "duration", "check", "max_cop_ratio", "reduction_pct",
            "against", "mujoco"]
    table = ResultTable(os.path.join(out, "experiment.csv"), cols, ["case", "method"])
    cases = experiment_cases()
    done = table.done()
    progress(sum((c[0], c[2]) in done for c in cases), len(cases), "experiment")
    try:
        from ..sim.mujoco_replay import replay_samples
    except ImportError:  # pragma: no cover - mujoco is optional
        replay_samples = None

    durations = {r["case"]: float(r["duration"]) for r in table.rows() if r["duration"]}
    for k, (name, r, method, against) in enumerate(cases):
        if (name, method) in done:
            continue
        task = Task(np.array(PAPER_DELTA), Cylinder(r, 0.2))
        res = plan(task, method)
        verdict = None
        if replay_samples is not None and res.trajectory is not None and not quick:
            verdict = replay_samples(res.trajectory.sample_1khz(), task.body).verdict
        d = res.duration if res.trajectory is not None else None
        if d is not None:
            durations[name] = d
        red = None if (against is None or d is None or against not in durations) else 100.0 * (1.0 - d / durations[against])
        table.append({"case": name, "radius": r, "method": method, "status": res.status.value, "duration": d,
                      "check": None if res.check is None else res.check.passed,
                      "max_cop_ratio": None if res.check is None else res.check.metrics.get("max_cop_ratio"),
                      "reduction_pct": red, "against": against, "mujoco": verdict})
        progress(k + 1, len(cases), "experiment")
    return table.path
