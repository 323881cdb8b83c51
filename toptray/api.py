"""``plan(task, method)``: run a planner, check its trajectory independently, return a PlanResult."""

from __future__ import annotations

import time

import numpy as np

from .check import check_samples
from .errors import Infeasible, InvalidInput
from .model import Task
from .planners.paper import plan_paper
from .planners.scurve_planner import plan_scurve
from .result import PlanResult, Status

PLANNERS = {
    "scurve": plan_scurve,
    "paper": plan_paper,
}

METHODS = ("scurve", "paper", "optimal")


def plan(task: Task, method: str = "paper") -> PlanResult:
    """Plan ``task`` with ``method`` and check the plan on its 1 kHz samples.

    Returns a :class:`~toptray.result.PlanResult` in every case: status FEASIBLE (analytic plans)
    or OPTIMAL with a trajectory that passed :func:`toptray.check.check_samples`; INFEASIBLE
    with the reason; FAILED when a plan was made but did not pass the check.
    Raises :class:`~toptray.errors.InvalidInput` for an unknown method.
    """
    if method not in PLANNERS:
        if method in METHODS:
            raise InvalidInput(f"method {method!r} is not available in this version")
        raise InvalidInput(f"unknown method {method!r} (choose from {', '.join(PLANNERS)})")
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            traj, info = PLANNERS[method](task)
    except Infeasible as exc:
        return PlanResult(method, Status.INFEASIBLE, None, time.perf_counter() - t0, str(exc))
    solve_time = time.perf_counter() - t0
    report = check_samples(traj.sample_1khz(), task)
    if not report.passed:
        return PlanResult(
            method, Status.FAILED, traj, solve_time, "plan failed the independent 1 kHz check: " + report.summary(), info, report
        )
    return PlanResult(method, Status.FEASIBLE, traj, solve_time, "plan passed the independent 1 kHz check", info, report)
