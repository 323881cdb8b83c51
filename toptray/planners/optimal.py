r"""Planner ``optimal``: the time-optimal tray motion from the CasADi NLP of :mod:`toptray.ocp`.

Procedure:

1. **Warm start** from the ``paper`` plan (falling back to ``scurve``): its progress and lean
   are sampled on the stage layout of the NLP, its phase durations set the block lengths.
   ``warm_start="cold"`` starts instead from a straight-line guess (s linear in time over
   T_0 = 2 p / v_max + v_max / a_max, tray level) — for comparison, and as the second start
   of steep lines (step 4).
2. **Solve** with IPOPT (default) or fatrop. IPOPT tries a start with the solvers of
   :data:`toptray.ocp.ATTEMPTS` in turn until one converges: limited-memory BFGS Hessians
   with two globalizations of the barrier update (each capped at
   :data:`toptray.ocp.QUASI_NEWTON_MAX_ITER` iterations), the exact Hessian, the exact Hessian
   with the monotone barrier update (:meth:`toptray.ocp.TrayOCP.attempt_solver` has the
   measurements behind the order). Every IPOPT round carries ``"attempt"`` and ``"hessian"``
   (``"limited-memory"`` or ``"exact"``; the monotone ones also ``"barrier": "monotone"``, those
   whose linear solver predicts the inertia ``"inertia": "predicted"``,
   :data:`toptray.ocp.PREDICTED_INERTIA_TRIES`).
   A limited-memory BFGS try can stall near an optimum, crawling along a flat valley; IPOPT's
   acceptable termination is set to detect that (:data:`toptray.ocp.STALL_ACCEPTABLE`), the
   try is reported as not converged and the point is finished by the exact-Hessian primal-dual
   warm start (attempt :data:`STALL_POLISH`), as is the last iterate of a try stopped at its
   iteration cap (:data:`CAP_STATUS`); should that fail, the next try follows.
3. **Check at 1 kHz and tighten.** The contact conditions and the angular and speed limits are
   imposed at the nodes and at interior points of every interval only. The trajectory rebuilt
   from the solution (exact integration of the jerks) is sampled at 1 kHz and judged by
   :func:`toptray.check.check_samples` against the *user's* task. Where a quantity exceeds its
   bound by the measured ratio rho > 1 + ``TIGHTEN_TARGET``, the planner's own copy of that bound
   is divided by rho ** ``TIGHTEN_OVERSHOOT`` (the contact margin: (1 - F_int) <- (1 - F_int) /
   rho ** 1.2), and the problem is
   re-solved warm from the last solution (should that primal-dual warm start fail, the tries of
   :data:`toptray.ocp.ATTEMPTS` from the same point, :data:`TIGHTENING_TRIES`); at most
   ``MAX_ROUNDS`` times.
4. **Never slower than the analytic plans.** The NLP is non-convex. Should the optimum from the
   requested start be slower than the faster of the ``paper`` and ``scurve`` plans (by more than
   ``NEVER_SLOWER_TOL``; or slower at all than a paper plan that beats the S-curve), it is
   solved again from the S-curve with tilting allowed, then (beyond the tolerance) without
   tilting (whose optimum is the exact S-curve), and the fastest converged solution is returned
   (``info["rounds"]`` lists every start). If none clears the bar, the whole plan is made
   once more on a mesh twice as fine (``refine``; a coarse mesh can be what keeps the optimum
   from following the analytic plan's tilting, see :data:`REFINED_N_MAX`), and if that does not
   clear it either, the result says so with a ``FAILED`` status; an analytic plan is never
   substituted. On a steep line (:data:`STEEP_LINES`) the ``cold`` start is solved right
   after the requested one, whatever its optimum, and the faster converged optimum is kept
   (then the bar decides, as above).
5. **Only optima of the problem posed are called optimal.** The level-tray optimum is a KKT
   point of the restricted problem (tilt fixed to zero), not of the tilted one: it is re-solved
   in the tilted problem (start ``"level-tray optimum"``). If that does not converge either, the
   plan is returned as ``FEASIBLE`` (it passes the check) with ``info["not_optimal"]`` saying
   why, never as ``OPTIMAL``.
6. **Free the middle.** The NLP's middle interval is a true cruise (zero acceleration and tilt
   rates at its start, zero jerks, :meth:`toptray.ocp.TrayOCP.bounds`), a restriction: the
   tray must stop rotating where the acceleration passes zero. The converged optimum (tilted)
   is re-solved with the middle free, cut into :data:`FREE_MIDDLE_INTERVALS` intervals, from
   that optimum (start ``"free middle"``, first try :data:`FREE_MIDDLE_FIRST_TRY`), checked and
   tightened as above; it replaces the true-cruise plan only if it converged, is faster and
   passes the 1 kHz check (``info["middle"]``: ``free``, ``true_cruise_duration``,
   ``intervals``, a ``note`` where it was kept). ``free_middle=False`` (CLI ``--true-cruise``)
   skips it; so does fatrop (:data:`FREE_MIDDLE_SOLVERS`).

The NLP's variables are scaled by the limits, except the angular accelerations, which IPOPT
solves scale by the warm-start plan's peak (:class:`toptray.ocp.MotionScales`, with the
measurements that chose this).

The result ``info`` carries the solver, its status and iterations, the solve time of each
round, the NLP's per-constraint residuals at the nodes, the tightened margin and limits.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace

import numpy as np

from .. import options
from ..check import check_samples, excess_ratios
from ..compiled import CompileError
from ..deadline import FORK_AVAILABLE, ForkedCall, usable_cores
from ..errors import Infeasible, InvalidInput, SolverFailed
from ..linear_solver import LINEAR_SOLVERS
from ..model import Task
from ..ocp import (ACCEPTABLE_STATUS, ATTEMPTS, MONOTONE_TRIES, NEAR_FALLBACK, NX, MotionScales, get_ocp,
                   split_middle)
from ..piecewise import JerkSegments
from .paper import plan_paper
from .scurve_planner import level_tray_limits, plan_scurve, trajectory_for

DEFAULT_N = 15
DEFAULT_INTERIOR = 2
#: 1 kHz acceptance of the planner's own result: ratios above 1 + this trigger a tightened re-solve
TIGHTEN_TARGET = 1e-6
#: a bound exceeded by rho is divided by rho ** this: a little more than the excess, because the
#: re-solved optimum moves and often exceeds the new bound again by a little (measured on 48
#: tasks, see toptray.ocp.TrayOCP.attempt_solver: 151 solves with 1.0, 113 with 1.2, T* longer
#: by 0.007 % on average, at most 0.015 %)
TIGHTEN_OVERSHOOT = 1.2


def tightened(bound: float, rho: float, overshoot: float = TIGHTEN_OVERSHOOT) -> float:
    """A bound exceeded by the ratio rho at 1 kHz, tightened for the next solve: bound /
    rho ** overshoot, and 1e-7 relative more so that the re-solve does not land on it."""
    return bound / rho**overshoot * (1.0 - 1e-7)


def tightened_margin(margin: float, rho: float, overshoot: float = TIGHTEN_OVERSHOOT) -> float:
    """The contact margin F for a contact excess rho: the support (1 - F) is :func:`tightened`."""
    return 1.0 - tightened(1.0 - margin, rho, overshoot)
MAX_ROUNDS = 5
#: lines whose elevation |theta| lies in this range [deg] are also solved from the ``cold`` start
#: (after the requested one, whatever its optimum), and the faster converged optimum is kept.
#: There the paper plan barely leans (3.5 deg on a horizontal line, 0.2-0.4 deg at 76-80 deg)
#: and its optimum is often a slower local one: the cold start's optimum leans the other way in
#: a phase. Measured by ``toptray bench --suite steep_lines`` (174 tasks: elevations 0-89 deg up
#: and down, 6 objects r = 3-9 mm, h = 0.2-0.25 m on 0.4-0.8 m lines), the cold start alone
#: against the chain without it (the paper start, then the S-curve starts where needed):
#:
#: ============  =====  =================================  =====================
#: abs(theta)    tasks  cold's T* against the chain's      plan time chain, cold
#: ============  =====  =================================  =====================
#: 0-55 deg      54     -0.01 %, -0.03 %                   17.3 s, 16.7 s
#: 55-84 deg     96     -0.80 %, -0.55 % (to -4.6 %)       78.4 s, 33.1 s
#: 84-90 deg     24     +0.07 %, +0.13 %                   28.4 s, 7.2 s
#: ============  =====  =================================  =====================
#:
#: (means, down and up). With both starts, on 55-84 deg: -0.81 % and -0.60 % on average (to
#: -4.56 %), in 113 s instead of 78 s. Near the vertical the chain's optimum is the faster one;
#: below 55 deg the two are the same on average. The default plan was not slower than the chain
#: without the cold start on any of the 174 tasks, but not by construction: a cold optimum that
#: clears the bar skips the S-curve starts, which that chain solves when its paper-start optimum
#: does not clear it.
STEEP_LINES = (55.0, 84.0)


def steep_line(task: Task) -> bool:
    """Whether the line's elevation is in :data:`STEEP_LINES`."""
    lo, hi = STEEP_LINES
    return bool(lo <= abs(np.degrees(task.elevation)) < hi)


#: a converged optimum may exceed the fastest analytic plan by this much relative before it is
#: reported as a worse local optimum. The NLP is non-convex and nearly degenerate where the
#: optimum is bang-bang (which of two adjacent intervals carries a 0.1 ms jerk ramp): its local
#: optima lie up to ~2e-4 above the exact S-curve where tilting cannot help (measured on the
#: regression lines), and up to 3.7e-4 on lines within 4 deg of the vertical (150 random tasks
#: with random limits, friction and margins: 9 above the bar by 5e-5 to 3.7e-4, all of them
#: such lines; with no tolerance the other starts and the mesh twice as fine did not reach the
#: bar either). 1e-3 is half of the issue's 0.2 % bar for the level-tray optimum.
NEVER_SLOWER_TOL = 1e-3
#: Wall-clock budget of one plan [s]: no new solve (tightening round or start) begins after it,
#: a running IPOPT solve stops at it within :data:`toptray.ocp.DEADLINE_CHECK_STEP` iterations
#: (its last iterate kept) and a fatrop solve is killed at it
#: (:func:`toptray.ocp.fatrop_deadline`); each IPOPT solve is also capped at
#: :data:`toptray.ocp.SOLVE_WALL_TIME`. Healthy plans of the
#: regression lines take 0.5-3 s; the property suite found very slender objects on long lines
#: (accelerations of 0.05 m/s^2) where the multi-start took about 90 s.
TIME_LIMIT = 60.0
#: Solver iterations one plan may spend (summed over its solves; no new solve begins once they
#: are spent, except the level-tray start): deterministic, unlike the time limit. The paper's
#: experiment takes 73; the slowest healthy plans of the property suite about 2000 (a start at
#: the 1000-iteration cap and its second try, then a converging start).
ITERATION_BUDGET = 4000
#: the finest mesh :func:`plan_optimal` refines to (intervals per phase): the 2N refinement is
#: made only up to it. Found by the property suite: a squat (h = 20 mm), low-friction (0.06)
#: cylinder on a 1 m line downwards, where tilting shortens the S-curve by 32 %: at N = 15 every
#: start converged 0.12 % above the `paper` plan, at N = 30 0.23 % below it
REFINED_N_MAX = 60
#: name of the start that re-solves the tilted problem from the level-tray optimum
POLISH_START = "level-tray optimum"
#: the ``attempt`` of a level-tray start whose guess is the S-curve exactly (its collocation gaps
#: at most EXACT_GUESS_TOL relative, :meth:`toptray.ocp.TrayOCP.gap_residual`): the optimum
#: itself, so the solve is IPOPT's primal-dual warm start from it (zero multipliers, the point
#: kept 1e-10 from its bounds) rather than a try of :data:`toptray.ocp.ATTEMPTS`, which first
#: pushes the point away from its many active bounds and then ends in a neighbouring local
#: optimum. Measured with --no-tilt (T against ruckig): the paper's line +3.2e-4 in 49 + 5
#: iterations before, -8e-9 in 25 now; 30 deg downwards +2.2e-4 before. Should the warm start
#: fail, the tries follow from the same guess.
EXACT_START = "exact start"
#: largest relative collocation gap of a guess that counts as exact (rounding of the S-curve's
#: evaluation is about 1e-15)
EXACT_GUESS_TOL = 1e-9
#: ramp bounds (in units of h_ref, the mean interval of the longer phase) tried in turn for the
#: level-tray start until a layout carries the S-curve exactly (:func:`toptray.ocp.exact_phase_layout`);
#: that start and its re-solve with tilt then keep the bound it needed
EXACT_RAMP_FACTORS = (1.0, 1.5, 2.0, 3.0)
#: the ``attempt`` of the exact-Hessian warm start that finishes a quasi-Newton try stopped at
#: IPOPT's acceptable level (a stall, :data:`toptray.ocp.STALL_ACCEPTABLE`). Measured (NLP time
#: of whole plans, against the same code without the stall test): 48 tasks (see
#: :meth:`toptray.ocp.TrayOCP.attempt_solver`) 28.8 -> 24.7 s in all, median 0.29 -> 0.27 s;
#: 40 seeded random tasks 39.3 -> 29.4 s, median 0.34 -> 0.28 s, all optimal, T* 0.06 % shorter
#: on average (one task 2.2 %, the others within 0.001 %); the paper's experiment at N = 20
#: 478 -> 154 iterations (3.2 -> 1.0 s)
STALL_POLISH = "warm start from stall"
#: a tightening round whose primal-dual warm start fails makes the tries of
#: :data:`toptray.ocp.ATTEMPTS` from the same point (the last round's optimum, the tightened
#: bounds) before the start is given up (as the robot NLP's rounds do). Found by the release
#: property profile (2026-12-24): a 1.70 m line 80 deg downwards (r = 1 mm, h = 0.37 m,
#: mu = 1.65, margin 0.22) with the angular velocity limit raised from 2.61 to 3.80 rad/s, whose
#: paper start's warm start ran to its 1000-iteration cap: the start was lost and the plan
#: (2.2751 s, from the cold start) 0.68 % slower than with the lower limit (2.2598 s), beyond
#: the property suite's 0.5 %; with the tries, 94 more iterations of limited-memory BFGS from
#: there and 2.2582 s
TIGHTENING_TRIES = True
#: IPOPT's status of a try stopped at its iteration cap (QUASI_NEWTON_MAX_ITER for the
#: quasi-Newton tries). Such a last iterate is polished like a stall (STALL_POLISH) before the
#: next try from the start: measured on 150 wide random tasks, 24449 -> 20039 iterations, T* the
#: same on 132, lower on 10 (by up to 1.8 %), higher on 8 (by up to 0.16 %); on 40 random tasks
#: 6465 -> 5191 iterations; on the 48-task grid the same iterations, NLP time +8 % (exact-Hessian
#: iterations cost more), T* lower on 3 (up to 0.62 %), higher on 3 (up to 0.07 %)
CAP_STATUS = "Maximum_Iterations_Exceeded"


class Budget:
    """What a plan may still spend: a wall-clock ``deadline`` (a ``time.monotonic()`` value) and
    a number of solver ``iterations``. The iteration budget makes the outcome a deterministic
    function of the task (the time limit is a safety net that depends on the machine)."""

    def __init__(self, time_limit: float, iterations: int):
        self.deadline = time.monotonic() + time_limit
        self.iterations_left = iterations

    def spend(self, iterations: int) -> None:
        self.iterations_left -= max(iterations, 0)

    @property
    def time_left(self) -> float:
        """Seconds until the deadline (negative once past it)."""
        return self.deadline - time.monotonic()

    @property
    def out_of_time(self) -> bool:
        return self.time_left < 0

    @property
    def spent(self) -> bool:
        return self.out_of_time or self.iterations_left <= 0


def exactly_at_rest(h: np.ndarray, jerk: np.ndarray, x_end: float) -> np.ndarray:
    """The jerks ``jerk + dj`` nearest to ``jerk`` (least-norm dj) whose chain, integrated from
    rest over the intervals ``h``, ends exactly at (x_end, 0, 0).

    The solver meets the collocation defects only to its tolerance, so the exact integration
    of its jerks ends a little off the rest state (measured up to 3e-6 in velocity, rad or rad/s
    on slender objects with long plans, where the check's rest tolerance is 1e-6). The end
    state is linear in the jerks, x_f = sum_k j_k (h_k^3/6 + h_k^2 R_k/2 + h_k R_k^2/2),
    v_f = sum_k j_k (h_k^2/2 + h_k R_k), a_f = sum_k j_k h_k (R_k: the time left after interval
    k), so three linear conditions fix it; dj is of the order of the residual divided by T^3."""
    rem = np.cumsum(h[::-1])[::-1] - h
    A = np.vstack([h**3 / 6 + h**2 * rem / 2 + h * rem**2 / 2, h**2 / 2 + h * rem, h])
    end = JerkSegments.from_jerks(h, jerk)
    err = np.array([x_end - end.x[-1], -end.v[-1], -end.a[-1]])
    return jerk + np.linalg.lstsq(A, err, rcond=None)[0]


def _trajectory_from_solution(task: Task, X: np.ndarray, U: np.ndarray):
    h = np.maximum(X[:-1, NX], 0.0)
    progress = JerkSegments.from_jerks(h, exactly_at_rest(h, U[:, 0], task.distance))
    lean = JerkSegments.from_jerks(h, exactly_at_rest(h, U[:, 1], 0.0))
    roll = JerkSegments.from_jerks(h, exactly_at_rest(h, U[:, 2], 0.0))
    traj = trajectory_for(task, progress, lean)
    traj.roll = roll
    return traj


def _reference_plan(task: Task):
    try:
        return ("paper",) + plan_paper(task)
    except Infeasible:
        return ("scurve",) + plan_scurve(task)


def _cold_guess(ocp, task: Task):
    lim = task.limits
    T0 = 2.0 * task.distance / lim.velocity + lim.velocity / lim.acceleration
    prog = JerkSegments.from_jerks([T0], [0.0], v0=task.distance / T0)
    X, U = ocp.guess(prog, None, (0.45 * T0, 0.1 * T0, 0.45 * T0), (0.01 * T0, 0.01 * T0))
    X[1:-1, 1] = task.distance / T0
    X[:, 2] = 0.0
    U[:, :3] = 0.0
    return X, U


def _vertical_line(task, scurve_plan, ocp, solver):
    """On a vertical line the exact S-curve is the optimum: with a_R along z, every lean lowers
    the normal force, f_n = (a_R - g).n - c |omega|^2 <= (a_R - g).z, so the only bounds on the line
    acceleration (a_max and no lift, f_n >= lambda m g) are never looser with the tray tilted, and
    the tipping and friction conditions are slack on a level tray (no tangential force). The
    time-optimal profile under those bounds is the jerk-limited S-curve (checked against ruckig
    in the tests); the NLP is not needed."""
    traj, sinfo = scurve_plan
    info = {
        "solver": solver, "return_status": "exact (vertical line)", "optimal": True, "converged": True, "iterations": 0,
        "rounds": [], "starts": 0, "n_variables": ocp.n_variables, "n_constraints": ocp.ng,
        "mesh_intervals": ocp.K, "build_time": ocp.build_time, "derivatives": ocp.derivatives,
        "linear_solver": ocp.linear_solver, "nlp_residuals": {},
        "planning_margin": task.margin, "warm_start": "none", "warm_start_duration": None,
        "tilt": False, "roll": False, "max_roll_deg": 0.0, "middle": {"free": False},
        "note": "vertical line: tilting cannot help; the optimum is the exact level-tray S-curve",
    }
    return traj, info


def _solve_from(task, ocp, start_name, ref_traj, ref_info, tilt, roll, max_rounds, budget, initial=None, exempt=False,
                multipliers=None, exact_only=False, free_middle=False, tightened_bounds=None, first_attempt=None):
    """One solve (with its tightening rounds, none begun once the :class:`Budget` is spent) from
    the given start, or from ``initial`` = (w0, h_ref, scale, ramp_max) of an earlier solve, with that
    solve's ``multipliers`` (lam_x, lam_g) if given (IPOPT's primal-dual warm start, then the
    tries of :data:`toptray.ocp.ATTEMPTS` should it fail); returns (traj, sol, rounds, margin,
    limits, (h_ref, scale, ramp_max)); ``exempt``: only the time limit counts; ``exact_only``: None
    unless the start is a level-tray S-curve carried exactly by the mesh (EXACT_START);
    ``free_middle``: the middle interval free instead of a true cruise
    (:meth:`toptray.ocp.TrayOCP.bounds`); ``tightened_bounds``: the (margin, limits) to begin
    with instead of the task's (those an earlier solve from ``initial`` was tightened to);
    ``first_attempt``: the first try (then its fallback of :data:`toptray.ocp.NEAR_FALLBACK`, if any,
    then those of ATTEMPTS) instead of ATTEMPTS' first.
    """
    N = ocp.N

    def spent():
        return budget.out_of_time if exempt else budget.spent

    exact_start = False
    if initial is not None:
        w0, h_ref, scale, ramp_max = initial
    elif start_name == "cold":
        X0, U0 = _cold_guess(ocp, task)
        h_ref = task.distance / task.limits.velocity / N
        ramp_max = h_ref
    else:
        # the jerk ramps of a level-tray S-curve: a_acc / j_max and a_dec / j_max
        a_acc, a_dec = level_tray_limits(task)
        ramps = (a_acc / task.limits.jerk, a_dec / task.limits.jerk)
        h_ref = max(ref_info["phase_times"][0], ref_info["phase_times"][2]) / N
        level = start_name == "scurve" and not tilt
        # the level-tray optimum is the S-curve itself: on a layout that carries it exactly, the
        # solve starts there (EXACT_START), with the ramp bound relaxed if it needs longer ramps
        # (if none does: the guess and the bound of h_ref, as for the other starts)
        for ramp_max in [h_ref * f for f in (EXACT_RAMP_FACTORS if level else (1.0,))] + [h_ref]:
            X0, U0 = ocp.guess(ref_traj.progress, ref_traj.lean if tilt else None, ref_info["phase_times"], ramps,
                               ramp_max=ramp_max, exact=level)
            exact_start = level and ocp.solver_name == "ipopt" and ocp.gap_residual(X0, U0) <= EXACT_GUESS_TOL
            if exact_start or not level:
                break
    if exact_only and not exact_start:
        return None
    if initial is None:
        # IPOPT: partly the warm start's magnitudes (MotionScales: the paper's experiment 64 instead of 113 iterations);
        # fatrop: the limits (with the plan's magnitudes it stalled on the paper's experiment)
        scale = None if (start_name == "cold" or ocp.solver_name != "ipopt") else MotionScales.from_plan(
            ref_traj.progress, ref_traj.lean if tilt else None, task.limits)
        w0 = ocp.pack(X0, U0)
    margin, limits = (task.margin, task.limits) if tightened_bounds is None else tightened_bounds
    rounds, traj, sol, lam = [], None, None, (None, None)
    for rnd in range(max_rounds + 1):
        params = ocp.params(task, margin, limits, h_ref, scale)
        lbx, ubx = ocp.bounds(task, limits, tilt=tilt, roll=roll, ramp_max=ramp_max, free_middle=free_middle)
        def solve(attempt, multipliers=(None, None), guess=None, label=None):
            sol = ocp.solve(params, lbx, ubx, w0 if guess is None else guess, *multipliers, attempt=attempt,
                            time_left=budget.time_left)
            budget.spend(sol.iterations)
            extra = {}
            warm = multipliers[0] is not None
            quasi_newton = ocp.solver_name == "ipopt" and not warm and attempt.startswith("quasi-newton")
            if ocp.solver_name == "ipopt":
                extra["attempt"] = label or ((STALL_POLISH if guess is not None else "warm start") if warm else attempt)
                extra["hessian"] = "limited-memory" if quasi_newton else "exact"
                if attempt in MONOTONE_TRIES and not warm:
                    extra["barrier"] = "monotone"
                if not warm and ocp.predicts_inertia(attempt):
                    extra["inertia"] = "predicted"  # (toptray.ocp.PREDICTED_INERTIA_TRIES)
            # (an acceptable point is never a success, toptray.ocp.converged)
            # (and a try at its iteration cap: its last iterate is finished the same way)
            stalled = quasi_newton and sol.return_status in (ACCEPTABLE_STATUS, CAP_STATUS)
            rounds.append({"start": start_name, "tilt": tilt, "status": sol.return_status,
                           "success": sol.success, "iterations": sol.iterations,
                           "solve_time": sol.solve_time, "margin": margin, "limits": asdict(limits), **extra})
            if stalled and np.all(np.isfinite(sol.w)):
                # a quasi-Newton stall near an optimum (toptray.ocp.STALL_ACCEPTABLE): the
                # exact-Hessian primal-dual warm start from there, to the full tolerance
                return solve(attempt, (sol.lam_x, sol.lam_g), guess=sol.w)
            return sol

        tries = list(ATTEMPTS)
        if rnd == 0 and exact_start:
            sol = solve("newton", (np.zeros(ocp.nw), np.zeros(ocp.ng)), label=EXACT_START)
            pending = tries  # (only if it failed)
        elif rnd == 0 and multipliers is not None and ocp.solver_name == "ipopt":
            sol = solve("newton", multipliers)
            pending = tries
        elif rnd == 0 and first_attempt is not None and ocp.solver_name == "ipopt":
            sol = solve(first_attempt)
            pending = ([NEAR_FALLBACK[first_attempt]] if first_attempt in NEAR_FALLBACK else []) + tries
        else:
            sol = solve(tries[0], lam)
            # (a tightening round, rnd > 0: should its primal-dual warm start fail, the tries of
            # ATTEMPTS from the same point, TIGHTENING_TRIES)
            pending = (tries[1:] if rnd == 0 else tries if TIGHTENING_TRIES else []) if ocp.solver_name == "ipopt" else []
        # the further tries of this start (toptray.ocp.ATTEMPTS)
        for attempt in pending:
            if sol.success or spent():
                break
            sol = solve(attempt)
        if not np.all(np.isfinite(sol.w)):
            traj = None
            break
        traj = _trajectory_from_solution(task, sol.X, sol.U)
        if not sol.success or rnd == max_rounds or spent():
            break
        report = check_samples(traj.sample_1khz(), task)
        if not report.metrics:  # non-finite samples: nothing to tighten by; the final check says so
            break
        rho_contact, rho = excess_ratios(report.metrics, task)
        # acceleration and jerk are exact bounds of the NLP (linear and constant on an interval)
        rho = {k: v for k, v in rho.items() if k not in ("acceleration", "jerk")}
        if rho_contact <= 1 + TIGHTEN_TARGET and all(r <= 1 + TIGHTEN_TARGET for r in rho.values()):
            break
        if rho_contact > 1 + TIGHTEN_TARGET:
            margin = tightened_margin(margin, rho_contact)
        changes = {k: tightened(getattr(limits, k), r) for k, r in rho.items() if r > 1 + TIGHTEN_TARGET}
        if changes:
            limits = replace(limits, **changes)
        w0, lam = sol.w, (sol.lam_x, sol.lam_g)
    return traj, sol, rounds, margin, limits, (h_ref, scale, ramp_max)


#: how long [s] past the plan's time limit a :class:`SpeculativeStart` is waited for before it
#: is killed and its start solved in-process (which then stops at once): its solves stop at the
#: time limit themselves, IPOPT's between two iterations
SPECULATION_GRACE = 5.0


class SpeculativeStart:
    """A start's :func:`_solve_from`, solved in a forked child (:class:`~toptray.deadline.ForkedCall`)
    while the caller solves the starts before it. The child begins with the caller's
    :class:`Budget` as it was at the fork, the caller's turn comes with less of it left (what the
    earlier starts spent); every decision of the solve (a further try, a tightening round) checks
    only whether iterations are left, so the child's result is the caller's own exactly if the
    caller still has more iterations left than the child spent (:meth:`take`)."""

    def __init__(self, fn):
        self._call = ForkedCall(fn)

    def take(self, budget: Budget):
        """The child's result, its iterations spent from ``budget``; None (to be solved in-process)
        if the child failed or the caller's budget would have changed its course."""
        try:  # (the child's solves stop at the plan's time limit; a child past it is killed)
            solved = self._call.result(max(budget.time_left, 0.0) + SPECULATION_GRACE)
        except RuntimeError:  # (DeadlineExceeded included)
            return None
        spent = sum(r["iterations"] for r in solved[2])
        if budget.iterations_left - spent <= 0:
            return None
        budget.spend(spent)
        return solved

    def cancel(self) -> None:
        self._call.cancel()


def speculative_start(fn) -> SpeculativeStart | None:
    """``fn`` (a start's solve) as a :class:`SpeculativeStart` where a second core can run it
    (``os.fork`` available, two usable cores), else None (solved in turn)."""
    return SpeculativeStart(fn) if FORK_AVAILABLE and usable_cores() >= 2 else None


def plan_optimal(
    task: Task,
    *,
    N: int = DEFAULT_N,
    interior: int = DEFAULT_INTERIOR,
    solver: str = "ipopt",
    warm_start: str = "paper",
    tilt: bool = True,
    roll: bool = True,
    max_rounds: int = MAX_ROUNDS,
    time_limit: float = TIME_LIMIT,
    iteration_budget: int = ITERATION_BUDGET,
    refine: bool = True,
    steep_cold_start: bool = True,
    level_start: bool = True,
    speculate: bool = False,
    compile: bool | None = None,
    free_middle: bool = True,
    linear_solver: str = "auto",
):
    """The time-optimal plan on the mesh of N intervals per phase (see the module docstring).

    ``refine``: should the plan on this mesh be slower than the fastest analytic plan (from
    every start), plan once more on a mesh twice as fine (:data:`REFINED_N_MAX` at most) with
    what is left of the time and iteration budget, and return that plan if it is not slower;
    ``info["mesh_refined"]`` then names both meshes and the first mesh's duration, and
    ``info["rounds"]`` lists the solves of both (each round with its ``N``). Returns
    (trajectory, info); ``time_limit`` None: no limit. ``steep_cold_start``: on a steep line
    (:data:`STEEP_LINES`) also solve the ``cold`` start (off for the robot's warm start, see
    :mod:`toptray.planners.robot_optimal`). ``level_start``: should the tilted starts' optimum be
    slower than the analytic plans, also solve the level-tray start (and its tilted polish), so
    that the result is never slower than the S-curve (off for the robot's warm-start re-plans,
    which are guesses only). ``speculate``: solve the tilted S-curve start, should there be one
    after the paper start, in a forked child at the same time as the paper start
    (:func:`speculative_start`); the same plan, sooner where it is needed (the robot's
    warm-start re-plans). ``compile``: True: the NLP's stage functions as compiled C
    (:data:`toptray.ocp.COMPILED_TRAY_FUNCTIONS`; compiled into the cache on first use, about
    2.5 s; :class:`~toptray.compiled.CompileError`, an InvalidInput, without a working compiler);
    None (default): the same where the system's C compiler works, else CasADi's evaluation
    (:data:`DEFAULT_DERIVATIVES`); False: CasADi's only. The same values bit for bit either way, so the
    same plan;
    ``info["derivatives"]`` says which ("compiled" or "sx"). ``free_middle``: re-solve the
    converged tilted optimum with the middle interval free instead of a true cruise (step 6 of
    the module docstring). Measured on 21 lines and objects (:data:`FREE_MIDDLE_INTERVALS`): 0.21 %
    shorter plans on average, faster on 20 of 21 (the 0.2 m lines by up to 1.1 %, the paper's
    experiment by 0.10 %), for 125 % more iterations (the paper's experiment 26 + 83); the free
    problem solved from the analytic plans' warm start instead ends in worse local optima on long
    lines (one free middle interval: the paper's experiment +0.39 %, 0.8 m at +28.6 deg +2.6 %).
    ``linear_solver``: IPOPT's (:data:`toptray.linear_solver.LINEAR_SOLVERS`): "auto" (default)
    toptray's LDLᵀ where the system's C compiler builds it (into the cache on first use, under a
    second), else MUMPS; "ldl" or "mumps" (not with fatrop); ``info["linear_solver"]`` says
    which. Not the same iterates bit for bit as MUMPS: the same plan on the paper's experiment,
    different local optima either way on some tasks (see :mod:`toptray.linear_solver`)."""
    options.choice("solver", solver, ("ipopt", "fatrop"))
    options.choice("warm start", warm_start, ("paper", "scurve", "cold"))
    N, interior = options.integer("mesh size N", N, 2), options.integer("interior points", interior, 0)
    max_rounds = options.integer("max rounds", max_rounds, 0)
    iteration_budget = options.integer("iteration budget", iteration_budget, 1)
    time_limit = options.time_limit(time_limit)
    tilt, roll, refine = (options.flag(n, v) for n, v in (("tilt", tilt), ("roll", roll), ("refine", refine)))
    steep_cold_start = options.flag("steep cold start", steep_cold_start)
    level_start, speculate = options.flag("level start", level_start), options.flag("speculate", speculate)
    free_middle = options.flag("free middle", free_middle)
    options.choice("linear solver", linear_solver, LINEAR_SOLVERS)
    if solver == "fatrop" and linear_solver != "auto":
        raise InvalidInput(f"linear solver {linear_solver!r} is IPOPT's; fatrop has its own")
    derivatives = DEFAULT_DERIVATIVES if compile is None else ("compiled" if options.flag("compile", compile) else "sx")
    t0 = time.monotonic()
    traj, info, slower = _plan_on_mesh(task, N, interior, solver, warm_start, tilt, roll, max_rounds, time_limit,
                                       iteration_budget, steep_cold_start, level_start, speculate, derivatives,
                                       free_middle, linear_solver)
    for r in info["rounds"]:
        r["N"] = N
    time_left, iterations_left = time_limit - (time.monotonic() - t0), iteration_budget - info["iterations"]
    if not (refine and slower and 2 * N <= REFINED_N_MAX and time_left > 0 and iterations_left > 0):
        return traj, info
    try:
        fine_traj, fine, fine_slower = _plan_on_mesh(task, 2 * N, interior, solver, warm_start, tilt, roll, max_rounds,
                                                     time_left, iterations_left, steep_cold_start, level_start,
                                                     speculate, derivatives, free_middle, linear_solver)
    except Infeasible:
        fine_traj, fine, fine_slower = None, None, True
    if fine is not None:
        for r in fine["rounds"]:
            r["N"] = 2 * N
    if fine is None or fine_slower or not fine["optimal"]:
        if fine is not None:
            info["rounds"] += fine["rounds"]
            info["iterations"] += fine["iterations"]
        if fine is None:
            outcome = "the solver failed without a usable iterate"
        elif fine_slower:
            outcome = f"the plan ({fine_traj.duration:.6f} s) was not faster than the analytic plan either"
        else:
            outcome = "no start converged"
        key = "note" if "note" in info else "not_optimal"  # a slower plan carries one of them
        info[key] += f"; on a mesh twice as fine (N = {2 * N}) {outcome}"
        return traj, info
    fine["rounds"] = info["rounds"] + fine["rounds"]
    fine["iterations"] += info["iterations"]
    fine["mesh_refined"] = {"from_N": N, "to_N": 2 * N, "from_duration": traj.duration,
                            "reason": f"the optimum on N = {N} ({traj.duration:.6f} s) was slower than the analytic plan"}
    return fine_traj, fine


#: the tray-level NLP's derivatives with ``compile=None`` (:func:`toptray.ocp.get_ocp`): "auto",
#: the stage functions compiled where the system's compiler works (since 2026-12-24; before,
#: "cached": only libraries already in the cache were used). Why: the paper experiment's
#: default plan 0.071 s of NLP compiled against 0.147 s with CasADi's evaluation (bench_optimal.py;
#: its exact-Hessian free-middle re-solve evaluates the Hessian 53 times, 0.24 against 1.2 ms a
#: call), for one compile per machine and interior-point count (about 2.5 s measured earlier; the
#: README's main job on a clean CI machine took 0.8 s longer with it). The robot NLP's own
#: functions (about 40-70 s to compile) stay opt-in (toptray.planners.robot_optimal)
DEFAULT_DERIVATIVES = "auto"

#: name of the start that re-solves the optimum with its middle interval free
FREE_MIDDLE_START = "free middle"
#: intervals of the free middle (the true cruise is one interval, checked exactly at one point;
#: free, its contact conditions are checked at the nodes and interior points, which one long
#: interval resolves poorly: its 1 kHz excess then tightens the margin of the whole plan).
#: Measured on 21 lines and objects, from the true-cruise optimum, with the limits as the units
#: of the scaled variables (before FREE_MIDDLE_SCALES; IPOPT iterations of the free-middle
#: solves in all, against 2488 for the true-cruise plans): 6 intervals: 0.186 % faster on
#: average, on 16 of 21, with 2150 iterations; 8: 0.196 %, 17 of 21, 1973 iterations; 12:
#: 0.215 %, 19 of 21, 2534.
#: The paper's experiment with 1 interval: re-solved tightened to 1.3279 s, 4.6 % slower than
#: the true cruise (which was kept); with 4: a contact excess of 2.3 % at 1 kHz, re-solved
#: tightened 0.2 % slower (kept); with 8: 1.2681 s, 0.14 % faster, no excess
FREE_MIDDLE_INTERVALS = 8

#: the units of the free-middle solve's scaled variables: all six peaks of the true-cruise
#: optimum it starts from (:meth:`toptray.ocp.MotionScales.from_plan`), not the limits, so that
#: a limit that does not bind does not change the plan. Measured: the paper's experiment with
#: the acceleration limit halved and doubled (it binds neither way) 1.26820 and 1.26813 s; with
#: the limits as units (as the first solve) 1.26813 and 1.26968 s. On the 21 lines of
#: FREE_MIDDLE_INTERVALS: 0.210 % faster on average, on 20 of 21, with 3099 iterations, against
#: 0.196 %, 17 of 21, 1973 iterations with the limits as units
FREE_MIDDLE_SCALES = ("v", "a", "j", "w", "alpha", "jr")
#: the solvers that make the free-middle re-solve. Not fatrop: measured on 4 lines from its
#: own true-cruise optimum, its free-middle solve stopped at its 3000-iteration cap on the
#: 0.2 m x and the 0.3 m y lines (28 and 44 s of plan instead of about 3 s), failed after 62
#: iterations on the paper's experiment and converged on the 0.5 m x line only
FREE_MIDDLE_SOLVERS = ("ipopt",)
#: the first try of the free-middle re-solve (then "quasi-newton-near", then the tries of
#: ATTEMPTS): the exact Hessian from the true-cruise optimum, the monotone barrier update from a
#: small mu (:data:`toptray.ocp.NEAR_ATTEMPTS`, with the measurements that chose it)
FREE_MIDDLE_FIRST_TRY = "newton-near"


def rolls(sol) -> bool:
    """Whether the solution ``sol`` (a :class:`toptray.ocp.RawSolution`) rolls the tray at all:
    any roll angle, rate, acceleration or jerk not exactly zero."""
    return bool(np.any(sol.X[:, 6:9] != 0.0) or np.any(sol.U[:, 2] != 0.0))


#: the free-middle re-solve of a true-cruise optimum without roll (:func:`rolls`, exactly zero:
#: every start is level about the line, and so stay the iterates, below) keeps the roll at zero
#: (the bounds of the roll variables zero; IPOPT keeps them, its bounds relaxed by 1e-8, since
#: fixing them would leave fewer free variables than equality constraints). Why this is the
#: same problem: every task is mirror-symmetric about the vertical plane of its line, and the
#: roll is odd under that mirror, so at a plan without roll the Lagrangian's gradient in the roll
#: variables is zero and its Hessian has no terms coupling them to the others: a KKT point with
#: the roll fixed at zero is one with the roll free, and IPOPT's iterates from a plan without
#: roll keep it at zero (measured: the largest roll of every plan on the 88 tasks of
#: toptray.ocp.NEAR_ATTEMPTS 0.0 exactly). What it saves: the roll block's curvature, uncoupled
#: but indefinite, made IPOPT perturb the whole Hessian in almost every iteration (the paper
#: experiment's re-solve: 43 of its 45 iterations perturbed, 23 of 40 with the roll at zero,
#: whose barrier terms make that block positive definite). Measured (2026-12-24, compiled): the
#: paper experiment's free-middle re-solve 44 -> 39 iterations (28 -> 23-24 ms), T* the same to
#: 4e-9; on the 88 tasks NLP 16.8 -> 15.4 s (median ratio 0.96), 22340 -> 19826 iterations, all
#: optimal, T* -0.0007 % on average (-0.051 % to +0.005 %).
#: ``info["middle"]["roll"]`` says whether the re-solve's roll was free (False: free wherever the
#: plan's is, as before)
FREE_MIDDLE_FIXES_ZERO_ROLL = True


def _free_the_middle(task, ocp, roll, max_rounds, budget, best, unit, all_rounds, derivatives):
    """The converged optimum ``best`` (a tuple of :func:`_plan_on_mesh`), re-solved with the
    middle free instead of a true cruise (``free_middle`` of :meth:`toptray.ocp.TrayOCP.bounds`),
    cut into :data:`FREE_MIDDLE_INTERVALS` intervals, from its solution and the margin and limits
    it was tightened to (then checked at 1 kHz and tightened as every solve); the rounds are
    appended to ``all_rounds``. Returns (the faster of the two, the ``info["middle"]`` record,
    the NLP of the returned plan).

    Why a second solve rather than the free middle from the start: from the analytic plans'
    warm start (which have a true cruise) the free problem ends in worse local optima on long
    lines (see :func:`plan_optimal`); from the true-cruise optimum, a feasible point of the
    free problem, it cannot end slower than that optimum unless it fails, and then the
    true-cruise optimum is kept."""
    traj0 = best[0]
    # (the roll stays at zero where the true-cruise optimum has none: FREE_MIDDLE_FIXES_ZERO_ROLL)
    roll = roll and (rolls(best[1]) or not FREE_MIDDLE_FIXES_ZERO_ROLL)
    record = {"free": False, "true_cruise_duration": traj0.duration, "intervals": FREE_MIDDLE_INTERVALS,
              "roll": roll}
    if budget.spent:
        record["note"] = "not run: budget spent"
        return best, record, ocp
    ocp_free = get_ocp(ocp.N, ocp.interior, ocp.solver_name, (), derivatives, FREE_MIDDLE_INTERVALS,
                       ocp.linear_solver_request)
    w0 = split_middle(ocp, ocp_free, best[1].w)
    # the units of the scaled variables: the true-cruise optimum's peaks (FREE_MIDDLE_SCALES)
    h_ref, _, ramp_max = unit
    scale = MotionScales.from_plan(traj0.progress, traj0.lean, task.limits, quantities=FREE_MIDDLE_SCALES)
    traj, sol, rounds, margin, limits, _ = _solve_from(
        task, ocp_free, FREE_MIDDLE_START, None, None, True, roll, max_rounds, budget,
        initial=(w0, h_ref, scale, ramp_max), free_middle=True, tightened_bounds=(best[3], best[4]),
        first_attempt=FREE_MIDDLE_FIRST_TRY)
    all_rounds += rounds
    if traj is None or not rounds[-1]["success"]:
        record["note"] = f"the free-middle solve did not converge ({rounds[-1]['status']}): the true-cruise optimum kept"
        return best, record, ocp
    if traj.duration >= traj0.duration:
        record["note"] = f"the free-middle optimum ({traj.duration:.6f} s) was not faster: the true-cruise optimum kept"
        return best, record, ocp
    if not check_samples(traj.sample_1khz(), task).passed:
        record["note"] = "the free-middle optimum did not pass the 1 kHz check: the true-cruise optimum kept"
        return best, record, ocp
    record["free"] = True
    return (traj, sol, rounds, margin, limits, None), record, ocp_free


def _plan_on_mesh(task: Task, N: int, interior: int, solver: str, warm_start: str, tilt: bool, roll: bool,
                  max_rounds: int, time_limit: float, iteration_budget: int, steep_cold_start: bool = True,
                  level_start: bool = True, speculate: bool = False, derivatives: str = DEFAULT_DERIVATIVES,
                  free_middle: bool = True, linear_solver: str = "auto"):
    """:func:`plan_optimal` on one mesh (its options checked there): (trajectory, info, slower
    than the analytic bar)."""
    budget = Budget(time_limit, iteration_budget)
    try:
        # (fatrop evaluates the SX NLP whatever is asked: one NLP per shape)
        ocp = get_ocp(N, interior, solver, (), derivatives if solver == "ipopt" else "sx", 1, linear_solver)
    except CompileError as exc:
        raise InvalidInput(f"compiling the tray-level NLP's stage functions or its linear solver needs a working C "
                           f"compiler: {exc}") from exc
    scurve_plan = plan_scurve(task)
    if task.horizontal_direction is None:
        return (*_vertical_line(task, scurve_plan, ocp, solver), False)
    ref_name, ref_traj, ref_info = ("scurve",) + scurve_plan if (warm_start == "scurve" or not tilt) else _reference_plan(task)
    # the fastest analytic plan is the bar a converged optimum must clear
    bar = min(ref_traj.duration, scurve_plan[0].duration)
    # starts: the requested one, then (only if its optimum is slower than the bar) the S-curve
    # with tilting allowed, then the level-tray problem, whose optimum is the exact S-curve
    starts = [(warm_start if warm_start == "cold" else ref_name, tilt)]
    # on a steep line the cold start too, whatever the first start's optimum (STEEP_LINES)
    steep = steep_cold_start and warm_start != "cold" and tilt and steep_line(task)
    if warm_start != "cold":
        if steep:
            starts.append(("cold", True))
        if tilt and ref_name != "scurve":
            starts.append(("scurve", True))
        if tilt and level_start:
            starts.append(("scurve", False))
    all_rounds, best, timed_out = [], None, False
    last_usable = None  # the last start's iterate that was finite (shown when no start converges)
    spec = None
    if speculate and ("scurve", True) in starts[1:]:
        spec = speculative_start(lambda: _solve_from(task, ocp, "scurve", *scurve_plan, True, roll, max_rounds, budget))
    try:
        for start_name, start_tilt in starts:
            # the level-tray start (cheap, and its optimum is the exact S-curve) is exempt from the
            # iteration budget, not from the time limit
            level = warm_start != "cold" and tilt and not start_tilt
            if all_rounds and (budget.out_of_time or (budget.spent and not level)):
                timed_out = True
                break
            # converged within the tolerance above the bar: only the level-tray start from the exact
            # S-curve (EXACT_START) can still give a faster plan, cheaply and surely. Except where the
            # bar is the paper plan and the optimum is slower than it: there tilting pays, and an
            # optimum behind the paper plan is a poor local one, not the discretisation scatter of
            # near-vertical lines (whose bar is the S-curve), so the tilted S-curve start is solved
            # too and the faster optimum kept. Found by the release property profile: a 2 mm x 11 mm
            # object on a 1.8 m line, 0.07 % behind its paper plan from the paper start, 0.55 % ahead
            # of it from the S-curve start
            within = best is not None and best[0].duration <= bar * (1 + NEVER_SLOWER_TOL)
            second_tilted = (start_name == "scurve" and start_tilt and best is not None
                             and ref_traj.duration < scurve_plan[0].duration and best[0].duration > bar)
            steep_start = steep and start_name == "cold"
            if within and not (level and scurve_plan[0].duration < best[0].duration) and not second_tilted \
                    and not steep_start:
                continue
            if start_name == "scurve":
                r_traj, r_info = scurve_plan
            else:
                r_traj, r_info = ref_traj, ref_info
            solved = spec.take(budget) if (spec is not None and start_name == "scurve" and start_tilt) else None
            if solved is None:
                solved = _solve_from(task, ocp, start_name, r_traj, r_info, start_tilt, roll, max_rounds, budget,
                                     exempt=level, exact_only=within and level)
            if solved is None:  # (its guess is not the S-curve exactly)
                continue
            traj, sol, rounds, margin, limits, unit = solved
            all_rounds += rounds
            ok = traj is not None and rounds[-1]["success"]
            unconfirmed = None
            if ok and tilt and not start_tilt:
                # the level-tray optimum is a KKT point of the restricted problem only: polish it in
                # the tilted one (its tilt gradient is not zero on an inclined line)
                # after an optimum within the tolerance above the bar: from the exact S-curve
                # (EXACT_START converged) with its multipliers, the tilted problem's primal-dual warm
                # start stays at (or moves down from) the S-curve instead of drifting to a slower
                # neighbour (near-vertical lines: 1-75 iterations). Not after slower starts: there it
                # took 156-223 iterations on the robot's re-plans (scaled limits), the tries from the
                # S-curve 36-51
                exact = within and rounds[0].get("attempt") == EXACT_START and rounds[0]["success"]
                polish = _solve_from(task, ocp, POLISH_START, None, None, True, roll, max_rounds, budget,
                                     initial=(sol.w, *unit), multipliers=(sol.lam_x, sol.lam_g) if exact else None) \
                    if not budget.spent else None
                if polish is not None:
                    all_rounds += polish[2]
                if polish is not None and polish[0] is not None and polish[2][-1]["success"] \
                        and polish[0].duration <= traj.duration * (1 + NEVER_SLOWER_TOL):
                    traj, sol, rounds, margin, limits, unit = polish
                elif polish is None:
                    unconfirmed = "the tilted problem from it was not solved: budget spent"
                elif polish[0] is not None and polish[2][-1]["success"]:
                    unconfirmed = f"the tilted problem from it converged to a slower plan ({polish[0].duration:.6f} s)"
                else:
                    unconfirmed = f"the tilted problem from it did not converge ({polish[2][-1]['status']})"
            # (after a converged optimum within the tolerance, a level-tray optimum the tilted
            # re-solve did not confirm does not replace it)
            if ok and (best is None or traj.duration < best[0].duration) and not (within and unconfirmed is not None):
                best, best_unit = (traj, sol, rounds, margin, limits, unconfirmed), unit
            if traj is not None:
                last_usable = (traj, sol, rounds, margin, limits, None)
            # (on a steep line not before the cold start)
            if best is not None and (warm_start == "cold" or best[0].duration <= bar) \
                    and not (steep and start_name == ref_name):
                break
    finally:
        if spec is not None:
            spec.cancel()
    middle = {"free": False}
    if free_middle and tilt and solver not in FREE_MIDDLE_SOLVERS:
        middle["note"] = f"the free-middle re-solve is made with {', '.join(FREE_MIDDLE_SOLVERS)} only"
    elif free_middle and tilt and best is not None and best[5] is None and best[2][-1]["success"]:
        best, middle, ocp = _free_the_middle(task, ocp, roll, max_rounds, budget, best, best_unit, all_rounds,
                                             derivatives)
    if best is None:
        # no start converged: keep the last finite iterate for inspection (a later start that
        # crashed or ran out of time gave none)
        best = last_usable if last_usable is not None else (traj, sol, rounds, margin, limits, None)
    traj, sol, rounds, margin, limits, unconfirmed = best
    info = {
        "solver": solver,
        "return_status": rounds[-1]["status"] if rounds else "not run",
        "optimal": bool(rounds and rounds[-1]["success"]),
        # whether the solve of the returned plan converged (its round's success), whatever
        # "optimal" says below of a converged plan slower than the analytic ones
        "converged": bool(rounds and rounds[-1]["success"]),
        "iterations": sum(r["iterations"] for r in all_rounds),
        "rounds": all_rounds,
        "starts": len({(r["start"], r["tilt"]) for r in all_rounds}),
        "n_variables": ocp.n_variables,
        "n_constraints": ocp.ng,
        "mesh_intervals": ocp.K,
        "build_time": ocp.build_time,
        "derivatives": ocp.derivatives,
        "linear_solver": ocp.linear_solver,
        "nlp_residuals": sol.residuals if sol is not None else {},
        "planning_margin": margin,
        "warm_start": warm_start if warm_start == "cold" else ref_name,
        "warm_start_duration": None if warm_start == "cold" else ref_traj.duration,
        "tilt": tilt,
        "roll": roll,
        "max_roll_deg": float(np.degrees(np.max(np.abs(sol.X[:, 6])))) if sol is not None else None,
        "middle": middle,
    }
    if traj is None:
        raise SolverFailed(f"the solver failed ({info['return_status']}) without a usable iterate", info)
    limit = f"{time_limit:g} s time limit" if budget.out_of_time else f"budget of {iteration_budget} iterations"
    slower = warm_start != "cold" and traj.duration > bar * (1 + NEVER_SLOWER_TOL)
    if slower and info["optimal"]:
        info["optimal"] = False
        tried = f"from {len({(r['start'], r['tilt']) for r in all_rounds})} of {len(starts)} starts before the " \
            f"{limit} ran out" if timed_out else "from every start"
        info["note"] = (
            f"converged to a local optimum ({traj.duration:.6f} s) slower than the analytic plan "
            f"({bar:.6f} s) {tried}"
        )
    elif slower and unconfirmed is None:
        # a non-converged last iterate slower than an analytic plan is of no use to anybody
        info["note"] = (
            f"solver did not converge ({info['return_status']}) and its last iterate ({traj.duration:.6f} s) is "
            f"slower than the analytic plan ({bar:.6f} s)" + (f"; the {limit} ran out" if budget.spent else "")
        )
    elif unconfirmed is not None:
        info["optimal"] = False
        info["not_optimal"] = (
            f"the plan is the level-tray optimum (the exact S-curve, {traj.duration:.6f} s): no tilted start converged "
            f"to a faster plan, and {unconfirmed}"
        )
    elif budget.spent:
        info["note_time"] = f"the {limit} ran out"
    return traj, info, slower
