"""``plan(task, method)``: run a planner, check its trajectory independently, return a PlanResult."""

from __future__ import annotations

import inspect
import time

import numpy as np

from .check import check_samples
from .errors import Infeasible, InvalidInput, SolverFailed
from .model import Task
from .planners.optimal import plan_optimal
from .planners.paper import plan_paper
from .planners.scurve_planner import plan_scurve
from .result import PlanResult, Status


def plan_paper_as_printed(task: Task):
    """The paper's planner with Eq. 2 as printed (benchmarks only; not a CLI method)."""
    return plan_paper(task, eq2_as_printed=True)


PLANNERS = {
    "scurve": plan_scurve,
    "paper": plan_paper,
    "optimal": plan_optimal,
    "paper-as-printed": plan_paper_as_printed,
}

#: the methods of the CLI; ``paper-as-printed`` is for the benchmarks (its plans fail the check)
METHODS = ("scurve", "paper", "optimal")


def _check_options(planner, options: dict, what: str) -> None:
    accepted = set(inspect.signature(planner).parameters) - {"task"}
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise InvalidInput(f"unknown option(s) {', '.join(unknown)} for {what}")


def _no_plan(method: str, exc: Infeasible, t0: float) -> PlanResult:
    """The result of a planner that raised: FAILED without a trajectory when the solver gave no
    usable iterate (:class:`SolverFailed`, no claim about the task), else INFEASIBLE."""
    status = Status.FAILED if isinstance(exc, SolverFailed) else Status.INFEASIBLE
    return PlanResult(method, status, None, time.perf_counter() - t0, str(exc), getattr(exc, "info", {}))


def _plan_robot(task: Task, method: str, options: dict) -> PlanResult:
    """A robot-level plan (``robot`` given): the joint-space optimum, judged by the Cartesian
    check (R kept within LINE_TOL of the line) and the joint check from the joint samples."""
    from .check import CheckReport
    from .planners.robot_optimal import LINE_TOL, plan_robot
    from .robot.check import check_joint_samples

    if method != "optimal":
        raise InvalidInput(f"a robot plan needs method 'optimal', got {method!r}")
    _check_options(plan_robot, options, "a robot plan")
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            traj, info = plan_robot(task, **options)
    except Infeasible as exc:
        return _no_plan(method, exc, t0)
    solve_time = time.perf_counter() - t0
    rtask = task.replace(start=np.array(info["start"]))
    smp = traj.sample_1khz()
    cart = check_samples(smp, rtask, position_tol=LINE_TOL)
    joints = check_joint_samples(traj.robot, smp.t, smp.q, np.array(info["start_q"]))
    report = CheckReport(cart.passed and joints.passed, {**cart.metrics, **joints.metrics}, cart.violations + joints.violations)
    result = PlanResult(method, Status.OPTIMAL, traj, solve_time, "robot plan passed the 1 kHz Cartesian and joint checks", info, report)
    result.samples = smp
    time_up = f" (the {info['time_limit']:g} s time limit ran out)" if info.get("time_limit_reached") else ""
    if not report.passed:
        why = "plan failed the independent 1 kHz check: " + report.summary()
        if not info["optimal"]:
            why = f"solver did not converge ({info['return_status']}) and its last iterate " + why[5:]
        result.status, result.message = Status.FAILED, why + time_up
    elif not info["optimal"]:
        result.status = Status.FEASIBLE
        why = info.get("not_optimal") or f"solver did not converge ({info['return_status']})"
        result.message = f"{why}{time_up}; the plan passes the checks but is NOT optimal"
    return result


def plan(task: Task, method: str = "optimal", **options) -> PlanResult:
    """Plan ``task`` with ``method`` and check the plan on its 1 kHz samples.

    ``options`` go to the planner (``optimal``: N, interior, solver, warm_start, tilt, roll;
    with ``robot="panda"`` the joint-space plan of :mod:`toptray.planners.robot_optimal`, with
    start_q, tray_offset, N, interior, solver, warm_start, tilt, time_limit).
    Returns a :class:`~toptray.result.PlanResult` in every case: OPTIMAL (optimizer converged)
    or FEASIBLE (analytic plan, or an optimizer iterate that is not optimal) with a trajectory
    that passed :func:`toptray.check.check_samples`; INFEASIBLE with the reason (no plan exists,
    or the line is out of the robot's reach); FAILED when a plan was made but did not pass the
    check, or when the solver gave no usable iterate (no trajectory; no claim about the task).
    Raises :class:`~toptray.errors.InvalidInput` for an unknown method or option.
    """
    if not isinstance(task, Task):
        raise InvalidInput(f"task must be a toptray.Task, got {type(task).__name__}")
    if not (isinstance(method, str) and method in PLANNERS):
        raise InvalidInput(f"unknown method {method!r} (choose from {', '.join(PLANNERS)})")
    if options.get("robot") is not None:
        return _plan_robot(task, method, options)
    options.pop("robot", None)
    _check_options(PLANNERS[method], options, f"method {method!r}")
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            traj, info = PLANNERS[method](task, **options)
    except Infeasible as exc:
        return _no_plan(method, exc, t0)
    solve_time = time.perf_counter() - t0
    report = check_samples(traj.sample_1khz(), task)
    optimizer = "optimal" in info
    if not report.passed:
        why = "plan failed the independent 1 kHz check: " + report.summary()
        if optimizer and info.get("not_optimal"):
            why = info["not_optimal"] + "; and it " + why[5:]
        elif optimizer and not info["optimal"]:
            why = f"solver did not converge ({info['return_status']}) and its last iterate " + why[5:]
        if info.get("note_time"):
            # a converged plan stopped before its tightening rounds, or a solve stopped by the limit
            why += f" ({info['note_time']}" + (" while tightening)" if info["optimal"] else ")")
        return PlanResult(method, Status.FAILED, traj, solve_time, why, info, report)
    if optimizer and not info["optimal"]:
        msg = info.get("note") or info.get("not_optimal") or f"solver did not converge ({info['return_status']})"
        if info.get("note_time"):
            msg += f" ({info['note_time']})"
        return PlanResult(method, Status.FAILED if "note" in info else Status.FEASIBLE, traj, solve_time,
                          msg + "; the plan passes the independent 1 kHz check but is NOT optimal", info, report)
    status = Status.OPTIMAL if optimizer else Status.FEASIBLE
    return PlanResult(method, status, traj, solve_time, "plan passed the independent 1 kHz check", info, report)
