r"""Planner ``optimal`` with ``robot="panda"``: the time-optimal joint motion of the Panda.

Procedure:

1. **Start.** q_0 is ``start_q`` (default :func:`~toptray.robot.panda.ready_configuration`);
   the tray must be level there. The line starts at R's position p_0 = FK(q_0) (the task's own
   ``start`` is replaced by it and reported in ``info["start"]``).
2. **Reachability first.** Inverse kinematics along the line (41 points, each seeded by the
   previous one) before any solve: a point that cannot be reached with a level tray, or a
   joint pinned at a position limit, gives :class:`~toptray.errors.Infeasible` with the joint
   and the place.
3. **Warm start.** The tray-level optimum of the same task (:mod:`toptray.planners.optimal`;
   with ``tilt=False`` the level one, and the robot NLP then keeps the tray level too)
   gives the mesh (its interval lengths; the cruise split into ``n_cruise`` parts) and, at every
   node, the tray pose and its derivatives; 6D IK gives q, least squares on the frame Jacobian
   give q' and q'' (drift from numeric Pinocchio's classical acceleration). The joint jerks are
   then fitted so that the guess is an exact constant-jerk chain from rest to rest near those
   node states (:func:`consistent_joint_guess`): the NLP starts with closed collocation gaps.
4. **Solve** the robot NLP (:mod:`toptray.robot.ocp`), then **check at 1 kHz and tighten** as the
   tray-level planner does: the contact margin, the Cartesian limits, the torque limits
   (``torque_scale``), the torque-rate limits (``rate_scale``; the samples' ``dtau``,
   :mod:`toptray.robot.trajectory`) and the joint velocity limits
   (``velocity_scale``) are divided by their measured excess rho on the exact 1 kHz samples
   (by rho^(1.2 * 2^k) for a bound that k earlier rounds have tightened already,
   :data:`REPEAT_OVERSHOOT_FACTOR`) and the problem is re-solved with a primal-dual warm start. Every solve tries the solvers of :data:`toptray.robot.ocp.ROBOT_ATTEMPTS` in
   turn until one converges (the first solve of a start leaves :data:`LAST_RESORT` for step 5).
   A level NLP (``tilt=False``) has further tries with other forms of its rows: after the
   failed tries of a first solve (:data:`LEVEL_TRIES`), and after the failed warm start of a
   tightening round while its rows are still equalities (:data:`LEVEL_WARM_TRY`); a tilting
   NLP's first solve has one, its node line rows as bands (:data:`TILTING_TRIES`).
   Where only limits that a slower pass over the same path lowers are exceeded (velocities,
   accelerations, jerks, torque rates), the plan stretched in time by the smallest factor s that
   brings them back (at most 1 + :data:`STRETCH_MAX`) is checked first and, if it passes, is the
   result instead of another round (``info["time_scale"]`` = s, else 1).
5. **Second start.** If no try of the first solve converged, steps 3-4 are repeated from the
   tray-level plan of the other analytic warm start (``scurve`` after ``paper`` and vice versa);
   a tilting plan whose first pass has failed from both is then solved from the level robot
   NLP's optimum (:data:`LEVEL_START`), and the tries of :data:`LAST_RESORT` (the monotone
   barrier update) are made only after the others have failed from every start. Should no
   solve of the tilting NLP converge, the level robot optimum is the plan (verified, not
   optimal: ``info["level_fallback"]``). Every round of ``info["rounds"]`` names its ``start``
   and its ``attempt`` (a try of ROBOT_ATTEMPTS, ``"warm start"`` for the primal-dual warm
   start of a tightening round, or a level NLP's form of its rows: LEVEL_TRIES, LEVEL_WARM_TRY).
6. **Time limit** (``time_limit``, :data:`ROBOT_TIME_LIMIT` by default): no solve (tray-level
   plan of the warm start, robot try, tightening round, start) begins once it has passed, and a
   running robot solve stops at it between two IPOPT iterations (status
   :data:`~toptray.deadline.TIME_UP_STATUS`), keeping its last iterate, which the check then
   judges (never labelled optimal). ``info["time_limit_reached"]`` says whether it ran out.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import asdict, replace

import numpy as np

from .. import options
from ..check import check_samples, excess_ratios
from ..compiled import CompileError
from ..errors import Infeasible, InvalidInput, SolverFailed
from ..model import Task
from ..robot.ik import joint_limit_margin, solve_ik, solve_ik_pose, tray_pose
from ..robot.ocp import LEVEL_BAND, LEVEL_RELAXED_BAND, LEVEL_ROWS, NJ, ROBOT_ATTEMPTS, get_robot_ocp
from ..robot.panda import DEFAULT_TRAY_OFFSET, load_panda, ready_configuration
from ..robot.trajectory import JointTrajectory
from .optimal import (DEFAULT_INTERIOR, MAX_ROUNDS, TIGHTEN_OVERSHOOT, TIGHTEN_TARGET, TIME_LIMIT, Budget, plan_optimal,
                      tightened, tightened_margin)

#: the base centre may leave the line between the points where the OCP holds it on the line;
#: 0.1 mm is the Panda's pose repeatability (Franka datasheet: +-0.1 mm)
LINE_TOL = 1e-4
#: a bound of the robot NLP exceeded at 1 kHz again after it was tightened is tightened with the
#: exponent (:data:`toptray.planners.optimal.TIGHTEN_OVERSHOOT`) times this per earlier round:
#: between the points of the coarse robot mesh the excess moves with the optimum and need not
#: shrink (a random task ran out of rounds with contact excesses 1.0017, 1.0047, 1.0025, 1.0017,
#: 1.0012 and failed the check)
REPEAT_OVERSHOOT_FACTOR = 2.0
N_CRUISE = 4
#: intervals per phase of the robot NLP: its Hessian costs ~1 ms per stage (RNEA, its
#: directional derivative and the frame kinematics, assembled stage-wise; 2.5 ms through
#: CasADi's derivatives of the whole graph), so a coarser mesh than the tray-level problem's
#: 15; the tray-level comparison in the results uses the same N
DEFAULT_ROBOT_N = 6
REACH_POINTS = 41
#: the tray-level plans of the warm start skip the cold start of steep lines
#: (:data:`toptray.planners.optimal.STEEP_LINES`): measured on the robot map's four lines in that
#: range ((0.1, +-0.3) and (0.2, +-0.3) m), with it the robot's T* changed by -0.16 %, +0.05 %,
#: +0.34 % and 0 %, and their plans took 27.9 s instead of 19.4 s (one run each)
STEEP_COLD_START = False
#: the re-plans of the warm start (:func:`_reference_for_robot`) are guesses: they need not
#: clear the analytic bar, so the level-tray start and its polish are left out
#: (``plan_optimal(level_start=False)``; the first tray-level plan keeps them). Measured with
#: ``compile=True``: the same robot plans (iterations and T* to the last digit) on the seven robot
#: regression lines, the 20 lines of the robot map and 17 of 18 reachable random tasks (one
#: -0.019 %), and the time outside the robot NLP 6.0 -> 4.7 s (seven lines), 10.4 -> 9.2 s
#: (robot map) and 18.1 -> 14.5 s (random tasks; the 0.3 m sideways line 1.4 -> 0.7 s)
REPLAN_LEVEL_START = False
#: the re-plans of the warm start solve their tilted S-curve start (run where the paper start's
#: optimum is slower than the paper plan: 14 of the 40 re-plans of the 20 lines of bench_robot
#: and the robot map) in a forked child alongside the paper start, where two cores are usable
#: (``plan_optimal(speculate=True)``): the same guess bit for bit, the S-curve start's time
#: (0.1-0.28 s) overlapped with the paper start's
SPECULATE_REPLANS = True
#: largest tray tilt [deg] of a start configuration: the object must stand on a level tray at
#: rest (0.01 deg would move the CoP of the paper's cylinder by 0.2 % of its radius)
START_TILT_TOL = 1e-4
#: a joint closer than this to a position limit along the line [rad] is reported as blocking
LIMIT_CLEARANCE = 1e-3
#: shortest interval of the robot NLP, in units of its time unit h_ref (the guess's longest
#: interval, about 0.1 s): 1e-4 h_ref, about 10 us. An interval of zero length makes its two end
#: nodes one point, and their line equalities two copies of the same two rows (a rank-deficient
#: Jacobian: IPOPT then ends in Error_In_Step_Computation or crawls to the acceptable level).
#: Measured with IPOPT on the robot map (16 reachable lines, r = 8 mm): the ramp at the end of
#: the acceleration phase collapsed on (0.5, 0, 0) and (0.5, 0, 0.1), whose first tries failed
#: (85 and 102 iterations); with this bound and without the node rows that repeated bounds
#: (:data:`toptray.robot.ocp.NPOINT`) every first try converged and the map took 82 s instead of
#: 177 s, the slowest line 8 s instead of 75 s, T* from 0.17 % shorter to 0.08 % longer (with
#: the bound alone: 94 s, T* up to 0.39 % longer). It can lengthen T* by at most h_min per
#: interval (2e-4 s in all at N = 6).
MIN_INTERVAL = 1e-4


#: Wall-clock budget of one robot plan [s] unless given (step 6 of the module docstring): a safety
#: net. The slowest healthy plans measured took about 70-80 s (a line of the robot map whose
#: first tries failed from both starts, before MIN_INTERVAL; 8 s since); the default never stops
#: those. None: no limit.
ROBOT_TIME_LIMIT = 600.0
#: the shortest time limit handed to a tray-level plan of the warm start [s]: what is left of the
#: robot plan's limit can fall just below zero between the check and the call
MIN_TRAY_TIME_LIMIT = 1e-3


#: the tray-level plans of the warm start keep their middle interval a true cruise
#: (``plan_optimal(free_middle=False)``): they are only guesses, the robot NLP's middle
#: intervals are free anyway, and the free-middle re-solve would add its iterations to every
#: plan. Measured with it on 6 lines (the 4 of bench_robot.py, (0.2, 0, 0), (0.3, 0, 0.1)):
#: robot iterations 166 + 14 against 74 + 21 on the paper's experiment, T* +0.04 %; the 0.5 m x
#: line's first solve at its 600-iteration cap, then 4 more solves, T* +0.7 % (62 s against 5 s);
#: fewer iterations on 2 lines; on the other 4 T* within 0.21 % (the (0.3, 0, 0.1) line -0.21 %)
WARM_START_FREE_MIDDLE = False


def _tray_time_limit(budget: Budget) -> float:
    """Time limit [s] of a tray-level plan inside a robot plan: what is left of the robot
    plan's, at most the tray-level planner's own default."""
    return max(MIN_TRAY_TIME_LIMIT, min(TIME_LIMIT, budget.time_left))


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def start_configuration(robot, start_q) -> np.ndarray:
    if start_q is None:
        return ready_configuration(robot)
    try:
        q0 = np.asarray(start_q, dtype=float).ravel()
    except (TypeError, ValueError):
        q0 = np.array([])
    if q0.size != NJ or not np.all(np.isfinite(q0)):
        raise InvalidInput(f"start configuration must be 7 finite joint angles [rad], got {start_q!r}")
    lim = robot.limits
    bad = np.nonzero((q0 < lim.position_min) | (q0 > lim.position_max))[0]
    if bad.size:
        j = int(bad[0])
        raise InvalidInput(f"start configuration: q{j + 1} = {q0[j]:.4f} rad is outside [{lim.position_min[j]:.4f}, {lim.position_max[j]:.4f}]")
    p, R = tray_pose(robot, q0)
    tilt = np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
    if tilt > START_TILT_TOL:
        raise InvalidInput(f"start configuration {np.round(q0, 4).tolist()}: the tray is not level (tilted {tilt:.3g} deg)"
                           + _level_suggestion(robot, p, q0))
    return q0


def _level_suggestion(robot, position, q0) -> str:
    """The tail of the not-level message: a configuration near q0 (IK from q0 with its
    null-space pull towards q0) with the tray level at the same point, printed to 1e-8 rad so
    that it passes as --start-q (rounding tilts the tray by about 1e-6 deg, START_TILT_TOL
    allows 1e-4), or that there is none (the IK does not reach a level tray there from q0)."""
    try:
        q, _ = solve_ik(robot, position, (0.0, 0.0, 1.0), q0)
    except Infeasible:
        return "; no level configuration puts the tray at the same point"
    return "; a level one with the tray at the same point: --start-q " + " ".join(f"{v:.8f}" for v in q)


def reachability(robot, task: Task, q0: np.ndarray, points: int = REACH_POINTS) -> list:
    """IK along the line from q0 with a level tray; raises Infeasible where it fails."""
    qs, q = [], q0
    for s in np.linspace(0.0, 1.0, points):
        p = task.start + s * task.delta
        try:
            q, _ = solve_ik(robot, p, (0.0, 0.0, 1.0), q, null_gain=0.0)
        except Infeasible:
            raise Infeasible(f"the line is not reachable by the Panda with a level tray: it leaves the workspace at "
                             f"{s * task.distance:.3f} m of {task.distance:.3f} m (point {np.round(p, 3).tolist()})") from None
        j, d = joint_limit_margin(robot, q)
        if d < LIMIT_CLEARANCE and s > 0:
            raise Infeasible(f"the line is not reachable by the Panda with a level tray: joint {j + 1} reaches its "
                             f"position limit at {s * task.distance:.3f} m (point {np.round(p, 3).tolist()})")
        qs.append(q)
    return qs


#: a tray-level interval shorter than this times the plan's median interval is one its optimum
#: collapsed (the shortest real jerk ramps are about 1e-2 of the median): :func:`_robot_mesh`
#: drops it
COLLAPSED_INTERVAL = 1e-3


def _robot_mesh(tray_traj, N: int, n_cruise: int):
    """Interval lengths of the robot layout from the tray-level plan's breaks: its intervals, the
    cruise split in ``n_cruise``, if it has all of them (none collapsed), else equal intervals.
    (Measured with the tray-level intervals bounded below by 1e-4 of their time unit, an
    experiment: the 0.3 m sideways line's collapsed ramp became a robot interval of 8.5 us, the
    guess's joint jerks its acceleration steps over it, and every robot try stopped at the
    600-iteration cap, 118 s in all, against 3.4 s from equal intervals.)"""
    h = np.diff(tray_traj.progress.breaks)
    h = h[h >= COLLAPSED_INTERVAL * np.median(h)]
    K_tray = 2 * N + 5
    if h.size == K_tray:
        hc = h[N + 2]
        return np.concatenate([h[: N + 2], np.full(n_cruise, hc / n_cruise), h[N + 3:]]), True
    K = 2 * N + 4 + n_cruise
    return np.full(K, tray_traj.duration / K), False


def _reach_seed(reach, position):
    """The configuration of the reachability path (:func:`reachability`; ``reach`` = (start,
    delta, qs)) at the point nearest to ``position`` along the line, None without one."""
    if reach is None:
        return None
    start, delta, qs = reach
    s = float(np.dot(np.asarray(position) - start, delta) / np.dot(delta, delta))
    return qs[int(np.clip(round(s * (len(qs) - 1)), 0, len(qs) - 1))]


def _warm_start(robot, tray_traj, durations, q_seed, reach=None):
    """States and inputs along the tray-level plan: the tray's full pose R(t) R_0 (R_0 the start
    orientation, so omega and alpha are the plan's), q by 6D IK, q' and q'' by least squares.
    Where the IK seeded by the previous node fails (the start's heading, the plan's tilt, a level
    tray), it is tried again from the reachability path's configuration nearest to the node
    (``reach``, see :func:`_reach_seed`): that path reached every one of its points with a level
    tray, and near the workspace's boundary a seed on another branch may not (measured: a
    0.53 m line at -137 deg azimuth, r = 11 mm, h = 52 mm, reported unreachable at 89 % of the
    line though its reachability check had passed)."""
    import pinocchio as pin

    t = np.concatenate([[0.0], np.cumsum(durations)])
    smp = tray_traj.sample(t)
    model, data, fid = robot.model, robot.model.createData(), robot.tray_frame
    ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    _, R0 = tray_pose(robot, q_seed)
    K1 = t.size
    Q, DQ, DDQ = np.zeros((K1, NJ)), np.zeros((K1, NJ)), np.zeros((K1, NJ))
    q = q_seed
    for k in range(K1):
        try:
            q = solve_ik_pose(robot, smp.position[k], smp.rotation[k] @ R0, q)
        except Infeasible:  # the start's heading is out of reach here: let the tray turn about its normal
            from_path = _reach_seed(reach, smp.position[k])
            seeds = [q] if from_path is None else [q, from_path]
            q = _ik_from_seeds(robot, smp.position[k], (smp.rotation[k][:, 2], (0.0, 0.0, 1.0)), seeds)
        J = pin.computeFrameJacobian(model, data, q, fid, ref)
        dq = np.linalg.lstsq(J, np.concatenate([smp.velocity[k], smp.omega[k]]), rcond=1e-9)[0]
        pin.forwardKinematics(model, data, q, dq, np.zeros(NJ))
        A0 = pin.getFrameClassicalAcceleration(model, data, fid, ref)
        rhs = np.concatenate([smp.acceleration[k] - A0.linear, smp.alpha[k] - A0.angular])
        Q[k], DQ[k], DDQ[k] = q, dq, np.linalg.lstsq(J, rhs, rcond=1e-9)[0]
    Q[0], DQ[0], DDQ[0], DQ[-1], DDQ[-1] = q_seed, 0.0, 0.0, 0.0, 0.0
    return consistent_joint_guess(durations, Q, DQ, DDQ)


def _ik_from_seeds(robot, position, normals, seeds):
    """IK of R at ``position`` with the first reachable of ``normals`` (the plan's tilt, then a
    level tray: the tilt may be out of reach at the workspace boundary), tried from each of
    ``seeds`` in turn; if none reaches, raises the :class:`~toptray.errors.Infeasible` of the
    first seed's last normal (the level tray's)."""
    failures = []
    for seed in seeds:
        for normal in normals:
            try:
                return solve_ik(robot, position, normal, seed, null_gain=0.0)[0]
            except Infeasible as exc:
                failures.append(exc)
    raise failures[len(normals) - 1]


#: (w_v, w_a) of :func:`consistent_joint_guess`: the joint-velocity and joint-acceleration
#: residuals count with (w_v T)^2 and (w_a T^2)^2 against the positions'. Measured on the paper's experiment (IPOPT iterations of the first robot solve):
#: the IK node states as they are (inconsistent with the cubics) 211; weights 1, 1: 143;
#: 0.1, 0.01: 106, the same optimum to 2e-8 relative; 10, 100: 129, and a worse local optimum.
GUESS_WEIGHTS = (0.1, 0.01)


def consistent_joint_guess(durations, Q, DQ, DDQ, weights=GUESS_WEIGHTS):
    r"""Joint states that satisfy the NLP's dynamics exactly, close to the IK node states.

    The IK states (Q, DQ, DDQ) at the K + 1 nodes are not the exact cubics of any constant jerk
    per interval: used as they are, the collocation gaps start at up to 0.06 of their scale and
    the solver spends its first iterations closing them. Per joint, the jerks j (one per
    interval of ``durations`` h) minimise

    .. math::

        \sum_k (q_k(j) - Q_k)^2 + (w_v T)^2 (\dot q_k(j) - DQ_k)^2 + (w_a T^2)^2 (\ddot q_k(j) - DDQ_k)^2

    over the states of the exact chain integrated from (Q_0, 0, 0) (T the duration, (w_v, w_a)
    = ``weights``), subject to ending at (Q_K, 0, 0). The node states are linear in j, so this is
    one equality-constrained least-squares problem per joint. Returns (Q, DQ, DDQ, jerk) of that
    chain."""
    h = np.asarray(durations, dtype=float)
    K, n = h.size, h.size + 1
    # states at node k of a unit jerk on interval i (zero before it): with d = t_k - t_{i+1} >= 0,
    # a = h_i, v = h_i^2 / 2 + h_i d, x = h_i^3 / 6 + h_i^2 d / 2 + h_i d^2 / 2
    t = np.concatenate([[0.0], np.cumsum(h)])
    on = np.arange(n)[:, None] >= np.arange(1, K + 1)[None, :]
    d = np.where(on, t[:, None] - t[None, 1:], 0.0)
    acc = np.where(on, h[None, :], 0.0)
    vel = np.where(on, h**2 / 2 + h * d, 0.0)
    pos = np.where(on, h**3 / 6 + h**2 * d / 2 + h * d**2 / 2, 0.0)
    basis = np.vstack([pos, vel, acc])  # (3 (K + 1), K)
    T = float(t[-1])
    w = np.concatenate([np.ones(n), np.full(n, weights[0] * T), np.full(n, weights[1] * T * T)])
    A = basis * w[:, None]
    E = basis[[n - 1, 2 * n - 1, 3 * n - 1]]
    kkt = np.block([[A.T @ A, E.T], [E, np.zeros((3, 3))]])
    target = np.vstack([Q - Q[0], DQ, DDQ]) * w[:, None]
    ends = np.vstack([Q[-1] - Q[0], np.zeros((2, Q.shape[1]))])
    jerk = np.linalg.lstsq(kkt, np.vstack([A.T @ target, ends]), rcond=None)[0][:K]
    states = basis @ jerk
    return Q[0] + states[:n], states[n:2 * n], states[2 * n:], jerk


def joint_ratios(robot, durations, Q, DQ, DDQ, jerk) -> dict:
    """Largest |value| / limit over the nodes of a joint guess: velocity, acceleration, jerk,
    torque and torque rate (secants between nodes)."""
    import pinocchio as pin

    lim = robot.limits
    model, data = robot.model, robot.model.createData()
    tau = np.array([pin.rnea(model, data, Q[k], DQ[k], DDQ[k]) for k in range(Q.shape[0])])
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(durations[:, None] > 1e-9, np.abs(np.diff(tau, axis=0)) / durations[:, None], 0.0)
    return {
        "velocity": float(np.max(np.abs(DQ) / lim.velocity)),
        "acceleration": float(np.max(np.abs(DDQ) / lim.acceleration)),
        "jerk": float(np.max(np.abs(jerk) / lim.jerk)),
        "torque": float(np.max(np.abs(tau) / lim.torque)),
        "torque_rate": float(np.max(rate / lim.torque_rate)),
    }


def _reference_for_robot(rob, task, q0, tray_traj, N, n_cruise, interior, solver, warm_start, budget: Budget,
                         rounds: int = 3, compile: bool | None = None, tray_info: dict | None = None, tilt: bool = True,
                         reach=None):
    """Warm start of the robot NLP: the tray-level optimum, re-planned with Cartesian limits
    scaled down by the joint limits' excess along it (velocity limits by the joint-velocity
    excess, acceleration by the acceleration/torque excess, jerk by the jerk/torque-rate
    excess), until the joint limits hold along it or ``rounds`` plans have been evaluated
    (``rounds`` - 1 re-plans, without the level-tray start: :data:`REPLAN_LEVEL_START`), none
    begun once ``budget`` is out of time; a start within the joint limits keeps IPOPT out of the
    far infeasible region.

    A tray-level plan whose solve did not converge (``info["converged"]``; ``tray_info``: the
    first plan's), such as a re-plan cut short by the time limit, can leave the line, and the
    arm may not reach its iterate there: that says nothing of the task (the line is reachable,
    :func:`reachability`), so the last guess is kept instead, or, for the first plan, the robot
    plan fails (:class:`~toptray.errors.SolverFailed`), never ``infeasible``."""
    lim = task.limits
    best = None
    converged = tray_info is None or tray_info.get("converged", True)
    for i in range(rounds):
        durations, layout_ok = _robot_mesh(tray_traj, N, n_cruise)
        try:
            states = _warm_start(rob, tray_traj, durations, q0, reach)
        except Infeasible as exc:
            if converged:
                raise
            if best is not None:
                break
            status = tray_info["return_status"]  # (not converged: the first plan's info is given)
            what = ("the time limit cut short the tray-level plan of the warm start" if budget.out_of_time else
                    "the tray-level plan of the warm start did not converge")
            raise SolverFailed(f"{what} ({status}), and its iterate leaves the Panda's reach: {exc}",
                               {"robot": "panda", "tray_level_status": status, "time_limit_reached": budget.out_of_time,
                                "rounds": []}) from exc
        r = joint_ratios(rob, durations, *states)
        best = (durations, layout_ok, states, lim)
        if max(r.values()) <= 1.0 or i + 1 == rounds or budget.out_of_time:
            break  # (no re-plan after the last evaluation: it would never be used)
        sv = max(1.0, r["velocity"]) * 1.02
        sa = max(1.0, r["acceleration"], np.sqrt(r["torque"])) * 1.02
        sj = max(1.0, r["jerk"], r["torque_rate"]) * 1.02
        lim = replace(lim, velocity=lim.velocity / sv, angular_velocity=lim.angular_velocity / sv,
                      acceleration=lim.acceleration / sa, angular_acceleration=lim.angular_acceleration / sa,
                      jerk=lim.jerk / sj, angular_jerk=lim.angular_jerk / sj)
        try:
            tray_traj, replan_info = plan_optimal(task.replace(limits=lim), N=N, interior=interior, solver=solver,
                                        warm_start=warm_start, tilt=tilt, refine=False, time_limit=_tray_time_limit(budget),
                                        steep_cold_start=STEEP_COLD_START, level_start=REPLAN_LEVEL_START,
                                        speculate=SPECULATE_REPLANS, compile=compile, free_middle=WARM_START_FREE_MIDDLE)
        except Infeasible:
            break
        converged = replan_info.get("converged", True)
    return best


#: the Cartesian limits of a task (:class:`~toptray.model.Limits` fields) and how often each is
#: differentiated in time: the order k of its quantity
CARTESIAN_LIMITS = {"velocity": 1, "acceleration": 2, "jerk": 3, "angular_velocity": 1, "angular_acceleration": 2,
                    "angular_jerk": 3}
#: the largest time stretch s - 1 (:meth:`~toptray.robot.trajectory.JointTrajectory.stretched`)
#: that replaces a tightening round. A plan run s times slower over the same path divides every
#: quantity of order k by s^k: the Cartesian and joint velocities (k = 1), accelerations (2) and
#: jerks (3) exactly, and the torque rates (terms of orders 1 to 3) by about s or more; the contact
#: conditions and the torques (with gravity) change either way, and the joint positions not at
#: all. So where only those limits are exceeded, the smallest stretch that brings them back is
#: tried first (the check judges it) if it makes the plan at most this much longer. On the paper's
#: experiment the 1 kHz excess of the angular acceleration, 3.2e-5 after the first tightening
#: round, was 7.9e-5 after the next round and gone after the one after it (5 iterations each);
#: a stretch by 1.6e-5 instead ends the plan there
STRETCH_MAX = 2e-4


def round_excess(rob, task, traj) -> dict | None:
    """The excess ratios (above 1: exceeded) of a robot plan on its exact 1 kHz samples, against
    the user's task and the robot's limits: "contact", the :data:`CARTESIAN_LIMITS`, "torque",
    "torque rate", "joint velocity", and "position": each joint's largest distance [rad] beyond
    its position range (< 0 inside); None where the samples are not finite."""
    smp = traj.sample_1khz()
    report = check_samples(smp, task, position_tol=LINE_TOL)
    if not report.metrics:
        return None
    rho_contact, rho = excess_ratios(report.metrics, task)
    lim = rob.limits
    # torque rates between the nodes: the NLP bounds them at the start of every interval
    # only, and they jump at the nodes with the joint jerk (the inertia matrix times the
    # jerk is a term of them), so the end of an interval is often the largest (a 15 mm x
    # 0.3 m cylinder on (0.2, 0, -0.3) m: 1.07 of the limit, and its plan failed the check
    # before this tightening)
    return {"contact": rho_contact, **rho, "torque": float(np.max(np.abs(smp.tau) / lim.torque)),
            "torque rate": float(np.max(np.abs(smp.dtau) / lim.torque_rate)),
            "joint velocity": float(np.max(np.abs(smp.dq) / lim.velocity)),
            "position": np.maximum(np.max(lim.position_min - smp.q, axis=0), np.max(smp.q - lim.position_max, axis=0))}


def within(ex: dict) -> bool:
    """Whether a plan's :func:`round_excess` meets the planner's own acceptance: every ratio at
    most 1 + TIGHTEN_TARGET, every joint inside its position range."""
    return not np.any(ex["position"] > 0.0) and all(v <= 1 + TIGHTEN_TARGET for k, v in ex.items() if k != "position")


def stretch_for(ex: dict) -> float | None:
    """The time stretch s that brings every exceeded limit of a plan's :func:`round_excess` back
    to its bound, rho^(1/k) for the largest; None where a quantity that a stretch does not lower
    is out (contact, torque, joint position) or s - 1 > :data:`STRETCH_MAX`."""
    orders = {**CARTESIAN_LIMITS, "joint velocity": 1, "torque rate": 1}
    if np.any(ex["position"] > 0.0) or ex["contact"] > 1 + TIGHTEN_TARGET or ex["torque"] > 1 + TIGHTEN_TARGET:
        return None
    s = max(ex[k] ** (1.0 / k_) for k, k_ in orders.items())
    return s if s - 1.0 <= STRETCH_MAX else None


#: the tries of ROBOT_ATTEMPTS made from a start only after the others have failed from every
#: start (:func:`plan_robot`): on 10 wide or short objects (r = 8-15 mm, h = 0.15-0.3 m, 7 lines)
#: the monotone barrier update converged from a start only where the filter try from it did as
#: well, and stopped at the 600-iteration cap (25-37 s) from 12 of 20 starts
LAST_RESORT = ("monotone",)
#: the tries of a level NLP's first solve from a start after those of its pass (:func:`plan_robot`)
#: failed, in this order: the pass's first solver with the other forms of the level rows
#: (:data:`toptray.robot.ocp.LEVEL_ROWS`); where one converges, the tightening rounds keep its
#: form (``info["level_rows"]``). After the pass's tries, not before them, so that a plan those
#: converge for stays as it was: on the steep lift (0.1, 0, 0.3) m the filter try converges (34 s
#: in all); another form right after the first try took 69 s there
LEVEL_TRIES = LEVEL_ROWS[1:]
#: a level NLP's first solve on a line shorter than this [m] tries the node bands
#: (``LEVEL_TRIES[0]``) first, then the pass's tries with the equalities, then the relaxed band:
#: on short lines the equalities' tries ran to their 600-iteration caps where the bands converged
#: (toptray.robot.ocp.LEVEL_ROWS). Measured 2026-12-24 on 8 level plans (tilt=False, compiled),
#: equalities first against bands first: (0.02, 0, 0) m, 3 mm x 5 cm, mu 1: 17.4 -> 1.4 s;
#: (0.03, 0.01, 0) m, 4 mm x 0.1 m: 25.4 -> 2.3 s; (0.02, 0, 0.01) m, 5 mm x 8 cm: 18.0 -> 1.1 s;
#: (0, 0.03, 0) m, 8 mm x 0.2 m: 26.6 -> 1.2 s (the same T* each); (0.01, 0.01, 0) m, 8 mm x
#: 0.2 m, where the equalities converged: 2.9 -> 3.2 s (T* 0.29 % shorter). On 4.5-8 cm lines,
#: (0.05, 0, 0), (0.04, 0.02, 0) and (0.08, 0, 0) m, the equalities converged first in 0.9-1.7 s
#: against 1.9-2.6 s with the bands first; hence 4 cm. On the robot map's 16 level plans (longer
#: lines) the bands first took 130 s against 100 s (LEVEL_ROWS)
LEVEL_BANDS_FIRST_BELOW = 0.04
#: the try of a tilting NLP's first solve from a start after those of its pass failed: every
#: node's line rows as bands (``LEVEL_ROWS[1]``, "node bands": the tilting NLP has no level rows),
#: for the reason they help a level NLP: on a short line the intervals collapse to their lower
#: bound and the line equalities of neighbouring nodes nearly repeat each other. Found on
#: (-0.046, 0.010, 0.048) m with a 9.6 mm x 0.13 m cylinder: every try with the equalities ran to
#: its 600-iteration cap or failed in its step computation, from the `paper`, `scurve` and level
#: optimum starts (the line multipliers of the last iterate 1e18, the collapsed intervals 1e-4 of
#: the time unit); with the bands the first try converged from each (280, 205 and 80 iterations,
#: 0.4083, 0.4133 and 0.4050 s); the plan was the verified level plan (0.4143 s) after 128 s.
#: Where it converges, the tightening rounds keep the form (``info["line_rows"]``)
TILTING_TRIES = LEVEL_ROWS[1:2]
#: the try of a level NLP's tightening round after its failed primal-dual warm start, where the
#: rows are still node equalities: the same warm start with the node bands (``LEVEL_ROWS[1]``);
#: then the node bands from the same point without multipliers, the primal tries of
#: ROBOT_ATTEMPTS with the equalities, and the relaxed band last; the later rounds keep the form
#: that converged. Right after the warm start: no warm start of the robot map's 16 level plans
#: failed (measured 2026-12-23), so those plans stay as they were. On a 3 cm line,
#: (0.03, 0.01, 0) m with a 4 mm x 0.1 m cylinder, the first solve converged (78 iterations) and
#: the warm start of its first tightening round stopped at its 150-iteration cap with
#: multipliers of 1e8, then every primal try at its 600-iteration cap: a verified but not
#: optimal plan after 37 s; this try converges there (87 iterations; optimal after 4.5 s). On
#: (0.02, 0, 0.01) m, 5 mm x 8 cm, it stopped at the cap too and the primal node bands converged
#: (142 iterations; optimal after 19 s instead of feasible after 48 s)
LEVEL_WARM_TRY = "warm start, node bands"
#: the start of a tilting plan (``tilt=True``) made only after the first pass of tries (every
#: try but LAST_RESORT's) has failed from both analytic starts: the level robot NLP
#: (``RobotOCP(level=True)``, its first solve from the level tray-level optimum) is solved, and
#: its optimum, a feasible point of the tilting NLP (the same variables, fewer rows), is the
#: tilting NLP's guess. Should the tilting NLP fail from there too (and with LAST_RESORT's tries
#: from the analytic starts), the level plan is returned, verified but not optimal
#: (``info["not_optimal"]``; ``info["level_rows"]`` names its rows' form). Found by a sample of
#: random robot tasks: a 9 cm line back, left and up from the ready configuration,
#: (-0.045, 0.049, 0.059) m, with a 14 mm x 0.15 m cylinder: all six tries from the two starts ran
#: to the 600-iteration cap (91 s, a failed plan); the level NLP converged (600 + 170 + 13
#: iterations, 15 s, 0.4894 s) and the tilting NLP from its optimum in 103 + 14 (2.1 s) to 0.4808 s.
#: On (-0.046, 0.010, 0.048) m with a 9.6 mm x 0.13 m cylinder the tilting NLP failed from the level
#: optimum too (and with the monotone tries): the verified level plan, 0.4143 s, after 128 s
#: instead of a failed one
LEVEL_START = "level robot optimum"


def _start_guess(ocp, rob, task, q0, N, n_cruise, interior, solver, start, budget: Budget,
                 compile: bool | None = None, tilt: bool = True, reach=None) -> dict:
    """The robot NLP's guess from one start: the tray-level optimum (level if not ``tilt``) from
    the analytic plan ``start`` on the robot's mesh (not refined), made robot-aware by
    :func:`_reference_for_robot`, as a stage-wise vector with its time unit and ramp bound."""
    tray_traj, tray_info = plan_optimal(task, N=N, interior=interior, solver=solver, warm_start=start, tilt=tilt,
                                        refine=False, time_limit=_tray_time_limit(budget), steep_cold_start=STEEP_COLD_START,
                                        compile=compile, free_middle=WARM_START_FREE_MIDDLE)
    guess = _reference_for_robot(rob, task, q0, tray_traj, N, n_cruise, interior, solver, start, budget,
                                 compile=compile, tray_info=tray_info, tilt=tilt, reach=reach)
    durations, layout_ok, (Q, DQ, DDQ, jerk), guess_limits = guess
    X0 = np.column_stack([Q, DQ, DDQ, np.append(durations, durations[-1])])
    U0 = np.column_stack([jerk, np.append(np.diff(durations), 0.0)])
    h_ref = float(np.max(durations[1:-1])) if durations.size > 2 else tray_traj.duration
    return {"w0": ocp.pack(X0, U0), "h_ref": h_ref, "ramp_max": h_ref if layout_ok else np.inf, "tray_traj": tray_traj,
            "tray_info": tray_info, "guess_limits": guess_limits}


def _from_level_optimum(ocp, rob, task, q0, tray_offset, N, interior, n_cruise, solver, derivatives, start, budget,
                        compile, reach, max_rounds, tries):
    """:data:`LEVEL_START`: the level robot NLP from the level tray-level optimum of ``start``,
    then, if that converged, the tilting NLP ``ocp`` from its optimum, each first solve with
    ``tries``. Returns (the level plan as (result, guess, level NLP) if it converged, else (),
    the level NLP's rounds, the tilting result or None if it was not solved); the rounds carry
    the start, the level NLP's also ``"nlp": "level"``."""
    level_ocp = get_robot_ocp(tray_offset, N, interior, n_cruise, solver, derivatives, True)
    lg = _start_guess(level_ocp, rob, task, q0, N, n_cruise, interior, solver, start, budget, compile, False, reach)
    if budget.out_of_time:
        return (), [], None
    level_out = _solve_rounds(level_ocp, rob, task, q0, lg["w0"], lg["h_ref"], lg["ramp_max"], max_rounds, tries, budget)
    for r in level_out["rounds"]:
        r["start"], r["nlp"] = LEVEL_START, "level"
    if not level_out["rounds"][-1]["success"] or budget.out_of_time:
        return (), level_out["rounds"], None
    tilted = _solve_rounds(ocp, rob, task, q0, level_out["sol"]["w"], lg["h_ref"], lg["ramp_max"], max_rounds, tries,
                           budget)
    for r in tilted["rounds"]:
        r["start"] = LEVEL_START
    return (level_out, lg, level_ocp), level_out["rounds"], tilted

def _solve_rounds(ocp, rob, task, q0, w0, h_ref, ramp_max, max_rounds, first_tries=tuple(ROBOT_ATTEMPTS),
                  budget: Budget | None = None):
    """The robot NLP from the guess ``w0``, checked at 1 kHz and tightened (at most
    ``max_rounds`` times); the first solve tries ``first_tries`` (of ROBOT_ATTEMPTS) in turn
    until one converges, every tightening round the primal-dual warm start and then all of
    ROBOT_ATTEMPTS (a level NLP: with the tries of LEVEL_TRIES after those of its first solve,
    the node bands before them on a line shorter than LEVEL_BANDS_FIRST_BELOW,
    and with LEVEL_WARM_TRY and the node bands after a failed warm start of a round while its
    rows are still equalities, the relaxed band last); once ``budget`` is out of time no further try or round begins, and the
    running solve is stopped (:meth:`toptray.robot.ocp.RobotOCP.solve`).
    Returns the last trajectory and solution, the rounds, whether the first solve converged
    and the tightened margin, torque and velocity scales and position margin, and the form of
    the rows it ended with (``rows_form``, :data:`toptray.robot.ocp.LEVEL_ROWS`)."""
    end = task.start + task.delta
    margin, limits, torque_scale, rate_scale, velocity_scale = task.margin, task.limits, 1.0, 1.0, 1.0
    pos_margin = np.zeros(NJ)
    rounds, lam, traj, sol, first_converged = [], None, None, None, False
    time_scale = 1.0
    level_rows = LEVEL_ROWS[0]  # (a level NLP's form of its rows; that of a try of LEVEL_TRIES once it converged)
    budget = budget or Budget(math.inf, math.inf)
    repeats = collections.Counter()  # rounds that have tightened each bound so far

    def overshoot(name: str) -> float:
        """The tightening exponent of a bound exceeded again: doubled with every repeat."""
        n = repeats[name]
        repeats[name] += 1
        return TIGHTEN_OVERSHOOT * REPEAT_OVERSHOOT_FACTOR**n

    def record(status, success):
        """The round of the current solve ``sol`` by ``attempt``, with the bounds it was solved with."""
        rec = {"status": status, "success": success, "iterations": sol["iterations"], "solve_time": sol["solve_time"],
               "margin": margin, "torque_scale": torque_scale, "rate_scale": rate_scale,
               "velocity_scale": velocity_scale, "limits": asdict(limits), "attempt": attempt}
        if ocp.level:
            rec["level_rows"] = rows_form
        return rec

    for rnd in range(max_rounds + 1):
        params = ocp.params(task, task.start, margin, limits, torque_scale, h_ref, rate_scale)
        lbx, ubx = ocp.bounds(q0, ramp_max, velocity_scale, pos_margin, MIN_INTERVAL * h_ref)
        tries = list(first_tries) if rnd == 0 else list(ROBOT_ATTEMPTS)
        level_solver = tries[0] if tries else None  # (the solver of the tries of LEVEL_TRIES)
        equalities = ocp.level and level_rows == LEVEL_ROWS[0]
        if rnd == 0 and tries and ocp.level and task.distance < LEVEL_BANDS_FIRST_BELOW:
            tries = [LEVEL_TRIES[0]] + tries + list(LEVEL_TRIES[1:])  # (LEVEL_BANDS_FIRST_BELOW)
        elif rnd == 0 and tries:
            tries += LEVEL_TRIES if ocp.level else TILTING_TRIES
        elif rnd > 0 and equalities:
            # (see LEVEL_WARM_TRY: the node bands first, from the warm start and then primal;
            # the relaxed band last)
            tries = [LEVEL_WARM_TRY, LEVEL_TRIES[0]] + tries + [LEVEL_TRIES[1]]
        if lam is not None:
            # a tightening round: the primal-dual warm start first; it can fail where the primal
            # tries (from the same point) do not
            tries = ["warm start"] + tries
        finite = None  # (the last try of this round that ended with a finite iterate)
        for i, attempt in enumerate(tries):
            level_try = attempt in LEVEL_TRIES  # (a try of another form of the rows: LEVEL_TRIES, TILTING_TRIES)
            warm = attempt in ("warm start", LEVEL_WARM_TRY)
            solver = "kkt-error" if warm else level_solver if level_try else attempt
            rows_form = attempt if level_try else LEVEL_ROWS[1] if attempt == LEVEL_WARM_TRY else level_rows
            sol = ocp.solve(params, lbx, ubx, end, w0, lam if warm else None, velocity_scale,
                            attempt=solver, position_margin=pos_margin, time_left=budget.time_left, level_rows=rows_form)
            if sol["success"]:
                level_rows = rows_form  # (the form that converged; unchanged but for a level try)
            if np.all(np.isfinite(sol["w"])):
                finite = (sol, attempt, rows_form)
            if sol["success"] or i + 1 == len(tries) or budget.out_of_time:
                break
            # IPOPT's barrier update can stall on this non-convex problem: the next try (ROBOT_ATTEMPTS)
            rounds.append(record(sol["status"] + f" ({attempt}; re-solved, {tries[i + 1]})", False))
        if finite is not None and finite[0] is not sol:
            # the last try crashed (no finite iterate) after one that ended unconverged: that
            # one's last iterate stays, not a success, for the check to judge (a try's crash is
            # no reason to show nothing)
            rounds.append(record(sol["status"] + f" ({attempt}; the iterate of {finite[1]} kept)", False))
            sol, attempt, rows_form = finite
        rounds.append(record(sol["status"], sol["success"]))
        first_converged = first_converged or (rnd == 0 and sol["success"])
        if not np.all(np.isfinite(sol["w"])):
            traj = None
            break
        X, U = sol["X"], sol["U"]
        traj = JointTrajectory(rob, q0, np.maximum(X[:-1, -1], 0.0), U[:, :NJ])
        if not sol["success"] or rnd == max_rounds or budget.out_of_time:
            break
        ex = round_excess(rob, task, traj)
        if ex is None:  # non-finite samples: nothing to tighten by; the final check says so
            break
        if within(ex):
            break
        s = stretch_for(ex)
        if s is not None:
            # only limits that a slower pass over the same path lowers are exceeded, and by
            # little: the stretched plan instead of a tightening round, if it passes the check
            stretched = traj.stretched(s)
            ex_s = round_excess(rob, task, stretched)
            if ex_s is not None and within(ex_s):  # (its 1 kHz samples, computed once, are the result's)
                traj, time_scale = stretched, s
                break
        rho_contact, rho_tau, rho_rate, rho_dq, over = (ex[k] for k in ("contact", "torque", "torque rate",
                                                                        "joint velocity", "position"))
        rho = {k: ex[k] for k in CARTESIAN_LIMITS}
        # joint positions between the constraint points: shrink the range by twice the overshoot
        pos_margin = pos_margin + 2.0 * np.maximum(over, 0.0)
        if rho_dq > 1 + TIGHTEN_TARGET:
            velocity_scale = tightened(velocity_scale, rho_dq, overshoot("joint velocity"))
        if rho_contact > 1 + TIGHTEN_TARGET:
            margin = tightened_margin(margin, rho_contact, overshoot("contact"))
        if rho_tau > 1 + TIGHTEN_TARGET:
            torque_scale = tightened(torque_scale, rho_tau, overshoot("torque"))
        if rho_rate > 1 + TIGHTEN_TARGET:
            rate_scale = tightened(rate_scale, rho_rate, overshoot("torque rate"))
        changes = {k: tightened(getattr(limits, k), r, overshoot(k)) for k, r in rho.items() if r > 1 + TIGHTEN_TARGET}
        if changes:
            limits = replace(limits, **changes)
        w0, lam = sol["w"], sol["lam"]
    return {"traj": traj, "sol": sol, "rounds": rounds, "first_converged": first_converged, "time_scale": time_scale,
            "margin": margin,
            "torque_scale": torque_scale, "rate_scale": rate_scale, "velocity_scale": velocity_scale,
            "position_margin": pos_margin, "rows_form": level_rows}


def plan_robot(task: Task, *, robot="panda", start_q=None, tray_offset: float = DEFAULT_TRAY_OFFSET, N: int = DEFAULT_ROBOT_N,
               interior: int = DEFAULT_INTERIOR, n_cruise: int = N_CRUISE, solver: str = "ipopt",
               warm_start: str = "paper", tilt: bool = True, max_rounds: int = MAX_ROUNDS, compile: bool | None = None,
               time_limit: float | None = ROBOT_TIME_LIMIT):
    """Time-optimal joint plan of the Panda for ``task`` (see the module docstring).
    ``compile``: True: the NLP's stage derivatives as compiled C (:mod:`toptray.compiled`;
    compiled on the first plan of a shape, then loaded from the cache); None (default): the
    compiled code if its libraries are in the cache, else CasADi's evaluation of the stage
    functions (the same values bit for bit, so the same plan; ``info["derivatives"]`` says
    which); False: CasADi's evaluation only. The tray-level plans of the warm start are made
    with the same ``compile`` (:func:`~toptray.planners.optimal.plan_optimal`, whose None
    compiles the tray-level functions where the compiler works; ``info["tray_level_derivatives"]``).
    ``time_limit`` [s]: the wall-clock budget of the whole plan (step 6), None for none.
    ``tilt`` False: the tray is kept level (the level-tray NLP, ``RobotOCP(level=True)``, from
    the level tray-level optimum: the robot's baseline without tray rotation; the tray may still
    turn about its normal).
    Returns (JointTrajectory, info); ``info["start"]`` is the actual start point of R."""
    if robot != "panda":
        raise InvalidInput(f"unknown robot {robot!r} (choose from panda)")
    if solver != "ipopt":
        # refused: RobotOCP builds the stage-wise fatrop form (final-pose rows after the last
        # stage), but fatrop does not solve it. On the paper's experiment from the IPOPT guess
        # (CasADi 3.7, fatrop 1.1.8, print level 5; IPOPT converges from it in 87 iterations):
        # the objective grew and fatrop went into restoration within 22 iterations, and it was
        # still there after 580 iterations (90 s; the dual infeasibility 1e14), also with the
        # line rows of the nodes declared as equalities. fatrop takes no user Hessian, so each
        # of its iterations also evaluates CasADi's derivatives of the whole MX graph (~100 ms).
        raise InvalidInput(f"robot plans are solved with ipopt only, got solver {solver!r}")
    tray_offset = options.real_in("tray offset", tray_offset, 0.0, 0.5, "m")
    N, interior = options.integer("mesh size N", N, 2), options.integer("interior points", interior, 0)
    n_cruise, max_rounds = options.integer("cruise intervals", n_cruise, 1), options.integer("max rounds", max_rounds, 0)
    options.choice("warm start", warm_start, ("paper", "scurve", "cold"))
    tilt = options.flag("tilt", tilt)
    derivatives = "cached" if compile is None else ("compiled" if options.flag("compile", compile) else "stagewise")
    budget = Budget(options.time_limit(time_limit), math.inf)
    rob = load_panda(task.body, tray_offset)
    q0 = start_configuration(rob, start_q)
    p0, _ = tray_pose(rob, q0)
    task = task.replace(start=p0)
    reach = (task.start, task.delta, reachability(rob, task, q0))  # (seeds of the warm start's IK)

    t0 = time.monotonic()
    try:
        ocp = get_robot_ocp(tray_offset, N, interior, n_cruise, solver, derivatives, not tilt)
    except CompileError as exc:
        raise InvalidInput(f"compiling the robot NLP's derivatives needs a working C compiler: {exc}") from exc
    # starts: the requested warm start, then, only if no try of the first solve converged, the
    # other analytic start of the tray-level plan. The robot NLP is chaotic for IPOPT: measured on
    # a 12 mm x 0.15 m cylinder on the paper's line, all three tries from the `paper` start's
    # guess failed (1000, 175, 1000 iterations) while the `scurve` start's tray-level optimum,
    # equal to 1e-9 s, gave a guess from which the first try converged in 292 iterations.
    # The tries of LAST_RESORT are made only once every start has failed the others.
    t_build = time.monotonic() - t0  # (about 0 when this process built the NLP before)
    t0 = time.monotonic()
    starts = [warm_start] + ([s for s in ("paper", "scurve") if s != warm_start] if warm_start != "cold" else [])
    passes = [p for p in (tuple(a for a in ROBOT_ATTEMPTS if a not in LAST_RESORT),
                          tuple(a for a in ROBOT_ATTEMPTS if a in LAST_RESORT)) if p]
    rounds, guesses, out, usable = [], {}, None, None
    level = None  # (LEVEL_START's level robot plan: its result, guess and NLP; () if it failed)
    for tries in passes:
        for start in starts:
            if out is not None and budget.out_of_time:
                break
            if start not in guesses:
                guesses[start] = _start_guess(ocp, rob, task, q0, N, n_cruise, interior, solver, start, budget, compile,
                                              tilt, reach)
            g = guesses[start]
            if budget.out_of_time:  # (the tray-level plans of the guess took the rest)
                break
            out = _solve_rounds(ocp, rob, task, q0, g["w0"], g["h_ref"], g["ramp_max"], max_rounds, tries, budget)
            for r in out["rounds"]:
                r["start"] = start
            rounds += out["rounds"]
            if out["traj"] is not None:
                usable = (out, g)
            if out["first_converged"]:
                break
        if out is None or out["first_converged"] or budget.out_of_time:
            break
        if tilt and level is None and tries == passes[0]:
            level, level_rounds, tilted = _from_level_optimum(ocp, rob, task, q0, tray_offset, N, interior, n_cruise,
                                                              solver, derivatives, starts[0], budget, compile, reach,
                                                              max_rounds, tries)
            rounds += level_rounds
            if tilted is not None:
                rounds += tilted["rounds"]
                if tilted["traj"] is not None:
                    out, usable = tilted, (tilted, guesses[starts[0]])
                if tilted["first_converged"]:
                    g = guesses[starts[0]]  # (the tray-level reference of the plan: the first start's)
                    break
    time_up = budget.out_of_time
    level_fallback = bool(level) and out is not None and not out["first_converged"]
    if level_fallback:
        # no tilting solve converged: the level robot optimum, a verified plan that is not optimal
        out, _, ocp = level
        g = guesses[starts[0]]
    if out is None:
        # where the time went: the NLP's build (the first plan of a shape in a process) counts
        t_guess = time.monotonic() - t0
        raise SolverFailed(f"the {time_limit:g} s time limit ran out before the robot NLP was solved (building the NLP "
                           f"took {t_build:.2f} s, the tray-level plans of its warm start {t_guess:.2f} s)",
                           {"robot": "panda", "time_limit": time_limit, "time_limit_reached": True, "rounds": [],
                            "build_time": t_build})
    if out["traj"] is None and usable is not None:
        # the last start gave no finite iterate (a crash): the last finite one, for inspection
        out, g = usable
    tray_traj, tray_info, guess_limits = (g[k] for k in ("tray_traj", "tray_info", "guess_limits"))
    traj, sol = out["traj"], out["sol"]
    margin, torque_scale, rate_scale, velocity_scale, pos_margin = (
        out[k] for k in ("margin", "torque_scale", "rate_scale", "velocity_scale", "position_margin"))

    info = {
        "robot": "panda",
        "tilt": tilt,
        # the form of the level rows of the returned plan's NLP (None: tilting, see LEVEL_TRIES)
        # and their widest band [rad]
        "level_rows": out["rows_form"] if ocp.level else None,
        "level_band": None if not ocp.level else LEVEL_RELAXED_BAND if out["rows_form"] == "relaxed" else LEVEL_BAND,
        # whether the plan is LEVEL_START's level robot optimum because no tilting solve converged
        "level_fallback": level_fallback,
        # the form of the node line rows of the returned plan's NLP (TILTING_TRIES, LEVEL_TRIES)
        "line_rows": LEVEL_ROWS[1] if out["rows_form"] == LEVEL_ROWS[1] else LEVEL_ROWS[0],
        "kinematics_backend": ocp.backend,
        "derivatives": ocp.derivatives,
        "solver": solver,
        "return_status": out["rounds"][-1]["status"],
        "optimal": bool(out["rounds"][-1]["success"]),
        "converged": bool(out["rounds"][-1]["success"]),  # (as tray-level plans report it)
        "iterations": sum(r["iterations"] for r in rounds),
        "solve_time_nlp": sum(r["solve_time"] for r in rounds),
        "rounds": rounds,
        "time_scale": out["time_scale"],
        "n_variables": ocp.nw,
        "n_constraints": ocp.ng,
        "mesh_intervals": ocp.K,
        "build_time": ocp.build_time,
        "start_q": q0.tolist(),
        "start": p0.tolist(),
        "tray_offset": tray_offset,
        "tray_level_duration": tray_traj.duration,
        "tray_level_status": tray_info.get("return_status"),
        "tray_level_derivatives": tray_info.get("derivatives"),
        "planning_margin": margin,
        "torque_scale": torque_scale,
        "torque_rate_scale": rate_scale,
        "velocity_scale": velocity_scale,
        "position_margin": pos_margin.tolist(),
        "dynamics_residual": sol["dynamics_residual"] if sol is not None else None,
        "nlp_residuals": sol.get("residuals", {}) if sol is not None else {},
        "warm_start_limits": {k: getattr(guess_limits, k) for k in ("velocity", "acceleration", "jerk", "angular_velocity",
                                                                   "angular_acceleration", "angular_jerk")},
        "time_limit": time_limit,
        "time_limit_reached": time_up,
    }
    if level_fallback:
        info["optimal"] = False
        info["not_optimal"] = ("the plan keeps the tray level: no solve of the tilting robot NLP converged (from the "
                               f"{' and '.join(starts)} starts, nor from the level robot optimum); it is the level robot "
                               "NLP's optimum")
    if traj is None:
        raise SolverFailed(f"the robot-level solver failed ({info['return_status']}) without a usable iterate"
                           + (f"; the {time_limit:g} s time limit ran out" if time_up else ""), info)
    return traj, info
