"""``plan(task, method)``: run a planner, check its trajectory independently, return a PlanResult."""

from __future__ import annotations

import inspect
import time

import numpy as np

from .check import check_samples
from .errors import Infeasible, InvalidInput
from .model import Task
from .planners.optimal import plan_optimal
from .planners.paper import plan_paper
from .planners.scurve_planner import plan_scurve
from .result import PlanResult, Status

PLANNERS = {
    "scurve": plan_scurve,
    "paper": plan_paper,
    "optimal": plan_optimal,
}

METHODS = tuple(PLANNERS)


def plan(task: Task, method: str = "optimal", **options) -> PlanResult:
    """Plan ``task`` with ``method`` and check the plan on its 1 kHz samples.

    ``options`` go to the planner (``optimal``: N, interior, solver, warm_start, tilt, roll).
    Returns a :class:`~toptray.result.PlanResult` in every case: OPTIMAL (optimizer converged)
    or FEASIBLE (analytic plan, or an optimizer iterate that is not optimal) with a trajectory
    that passed :func:`toptray.check.check_samples`; INFEASIBLE with the reason; FAILED when a
    plan was made but did not pass the check. Raises :class:`~toptray.errors.InvalidInput` for
    an unknown method or option.
    """
    if method not in PLANNERS:
        raise InvalidInput(f"unknown method {method!r} (choose from {', '.join(PLANNERS)})")
    accepted = set(inspect.signature(PLANNERS[method]).parameters) - {"task"}
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise InvalidInput(f"unknown option(s) {', '.join(unknown)} for method {method!r}")
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            traj, info = PLANNERS[method](task, **options)
    except Infeasible as exc:
        return PlanResult(method, Status.INFEASIBLE, None, time.perf_counter() - t0, str(exc))
    solve_time = time.perf_counter() - t0
    report = check_samples(traj.sample_1khz(), task)
    optimizer = "optimal" in info
    if not report.passed:
        why = "plan failed the independent 1 kHz check: " + report.summary()
        if optimizer and not info["optimal"]:
            why = f"solver did not converge ({info['return_status']}) and its last iterate " + why[5:]
        return PlanResult(method, Status.FAILED, traj, solve_time, why, info, report)
    if optimizer and not info["optimal"]:
        msg = info.get("note") or f"solver did not converge ({info['return_status']})"
        return PlanResult(method, Status.FAILED if "note" in info else Status.FEASIBLE, traj, solve_time,
                          msg + "; the plan passes the independent 1 kHz check but is NOT optimal", info, report)
    status = Status.OPTIMAL if optimizer else Status.FEASIBLE
    return PlanResult(method, status, traj, solve_time, "plan passed the independent 1 kHz check", info, report)
