r"""The robot-level time-optimal control problem: the Panda's joints carry the tray along the line.

Problem. Joint positions q, velocities and accelerations (7 each) are the states, the joint
jerks the inputs; free final time T:

.. math::

    \min T \quad\text{s.t.}\quad \dddot q = j, \quad q(0) = q_0, \ \dot q = \ddot q = 0 \text{ at both ends},
    \quad p(q(T)) = p_0 + \Delta,\ n(q(T)) = z,

    e_{1,2}\cdot(p(q) - p_0) = 0 \ \text{(on the line)}, \quad
    g_{contact}(R, \omega, \alpha, a) \ge 0, \quad |v|, |a|, |\dot a|, |\omega|, |\alpha|, |\dot\alpha| \le \text{limits},

    q_{min} \le q \le q_{max},\ |\dot q| \le \dot q_{max},\ |\ddot q| \le \ddot q_{max},\ |j| \le j_{max},\
    |\tau| \le \tau_{max},\ |\dot\tau| \le \dot\tau_{max}, \quad \tau = \mathrm{RNEA}(q, \dot q, \ddot q).

With ``level`` (a plan with ``tilt=False``, the level-tray baseline of the robot) the tray's
normal n(q) also stays vertical, n_x = n_y = 0, at every node (equalities) and interior point
(within :data:`LEVEL_BAND`): the tray may still turn about its normal.

The tray pose, velocity and classical acceleration (p, R, v, omega, a, alpha) come from the
CasADi kinematics of :mod:`toptray.robot.casadi_dynamics`. The torques are the RNEA of the
robot with the tray plate and the object as one more body on joint 7 (``rnea_load`` of
:func:`~toptray.robot.casadi_dynamics.robot_functions`), whose mass, radius and height are
parameters: one NLP (and one compiled library) serves every object. The contact conditions are the same
code as in the tray-level problem (:func:`toptray.physics.contact_state`); Cartesian jerk,
angular jerk and torque rate are the directional derivatives of a, alpha and tau along
(q', q'', j) (``casadi.jtimes``).

Transcription. As in :mod:`toptray.ocp`: constant jerk per interval (exact cubic integration),
each interval with its own length h_k, equal inside a block, with the block layout of the
tray-level problem (jerk ramp, N intervals, jerk ramp per phase) except that the cruise block
has ``n_cruise`` intervals (a straight Cartesian cruise is not a cubic in joint space). Path
constraints: all of them at every node; the line, contact, speed, acceleration, angular
velocity and acceleration, joint position and velocity constraints also at ``interior`` points
per interval (the jerks, torques and torque rates, whose derivatives dominate the cost of the
Hessian, at the nodes only; between them the 1 kHz check judges and the planner tightens).
The line is held by equalities at the nodes (dropped at the first node, where q_0 is fixed,
and at the ends of the jerk ramps from and to rest, :func:`free_line_nodes`) and within
:data:`INNER_LINE_BAND` at the interior points. Stage-wise variable order; the
stage functions are mapped over the stages, on two threads in CasADi's evaluation and one
stage after the other when compiled (:data:`COMPILED_THREADS`).

Derivatives. IPOPT gets the Hessian of the Lagrangian and the constraint Jacobian assembled
from one Hessian (in three parts, :func:`hessian_parts`) and one Jacobian per stage
(:func:`stagewise_hessian`, :func:`stagewise_jacobian`): the Hessian is block diagonal in the
stage-wise order and the Jacobian block bidiagonal, and evaluating the stage functions directly
costs 22 ms and 7 ms per call on the paper's experiment (N = 6, 22 stages) where CasADi's
derivatives of the whole MX graph cost 55 ms and 24 ms. The values are the same to rounding
(tested against CasADi's); ``derivatives="auto"`` uses CasADi's, ``derivatives="compiled"``
the stage functions (the large derivative functions, and the gaps and path rows of the
constraints, :func:`compiled_function_names`) compiled to machine code (:mod:`toptray.compiled`, cached on
disk), ``derivatives="cached"`` those libraries if they are all in the cache (compiling
nothing), else CasADi's evaluation of the stage functions; the compiled code gives the same
values bit for bit, so the plan is the same either way (``derivatives`` of the built NLP says
which it uses).
"""

from __future__ import annotations

import functools
import time

import casadi as ca
import numpy as np

from ..compiled import renamed, stage_library
from ..deadline import IterationDeadline
from ..model import Cylinder
from ..ocp import NO_PARAMETER_MULTIPLIERS, ROBUST_OPTIONS, WARM_START_OPTIONS, converged, iterations, scaled_solve, solver_variant
from ..physics import contact_state
from ..stagewise import (derivation_key, final_derivatives, mapped_constraints, stage_derivatives,
                         stage_part_derivatives, stagewise_hessian, stagewise_jacobian)
from .casadi_dynamics import robot_functions

#: IPOPT's iteration cap of a tightening round's primal-dual warm start: the converged ones took
#: 5-61 iterations on 80 random tasks (71 rounds) and at most 54 on 32 more, where one ran to the
#: cap of a robot solve (600, 15 s) and the next try from the same point converged in 109; the
#: slow task of the robot property test ran 460 iterations to IPOPT's acceptable level (12.6 s,
#: not converged), then the next try converged in 130. At this cap both give way after 150
#: iterations (4 s) and end with the same plans; every round that converges within it is the
#: same solve
ROBOT_WARM_MAX_ITER = 150
#: IPOPT options of the robot's tightening rounds: the tray-level primal-dual warm start with the
#: variables, slacks and multipliers pushed 1e-3 (not 1e-8) into their bounds. A tightening round
#: of the robot changes the contact margin by about 2 % (N = 6; the tray level's by 0.15 %), so
#: the previous optimum is well outside the new feasible set; kept 1e-8 from the bounds, IPOPT
#: then took tiny steps for tens of iterations. Measured (iterations of the first tightening
#: round): paper's experiment 77 -> 25, the sideways line 31 -> 10, the same T*. The warm
#: solver stops at ROBOT_WARM_MAX_ITER iterations.
ROBOT_WARM_START_OPTIONS = {k: (1e-3 if ("push" in k or "frac" in k) else v) for k, v in WARM_START_OPTIONS.items()}
#: IPOPT's iteration cap of one robot solve: the converged first solves measured on 12 lines and
#: objects took 63-462 iterations (median about 160); a try that fails costs up to this many
#: (about 50 ms each) before the next try or start
ROBOT_MAX_ITER = 600
#: the tries of a robot solve, in order, and the IPOPT options each changes; a try is made only
#: when the ones before it failed. The first (also the globalization of the warm start) globalizes
#: IPOPT's adaptive barrier update by the KKT error: measured on 6 lines (the 4 of bench_robot.py,
#: (0.2, 0, 0), (0.3, 0, 0.1)), the default objective-constraint filter converged on 5 and stopped
#: with Error_In_Step_Computation on the 0.5 m x line (297 iterations; the monotone retry the same
#: after 204), the KKT error converged on all 6 (the x line in 285 iterations), within 0.05 % of
#: the same T* elsewhere.
ROBOT_ATTEMPTS = {
    "kkt-error": {},
    "filter": {"ipopt.adaptive_mu_globalization": "obj-constr-filter"},
    "monotone": ROBUST_OPTIONS,
}

NJ = 7
NXS, NUS = 3 * NJ + 1, NJ + 1  # (q, dq, ddq, h), (jerk, dh)
PARAMS = ("p0x", "p0y", "p0z", "e1x", "e1y", "e1z", "e2x", "e2y", "e2z", "radius", "height", "friction", "mass",
          "margin", "min_normal", "v_max", "a_max", "j_max", "w_max", "alpha_max", "jr_max", "torque_scale", "rate_scale",
          "h_ref")
NP = len(PARAMS)
#: rows of an interior point: line, contact, speed, acceleration, angular velocity and
#: acceleration, joint position and velocity
INNER_ROWS = (("line", 2), ("contact", 4), ("cartesian", 4), ("position", NJ), ("velocity", NJ))
NINNER = sum(n for _, n in INNER_ROWS)
#: rows of a node: those of an interior point but the joint positions and velocities (NCOMMON),
#: then the torques (NPOINT). The node's joint positions and velocities are states with the
#: same limits as bounds (:meth:`RobotOCP.bounds`); as rows too they would repeat the bounds, and
#: a joint at its velocity limit at a node would give two identical active constraints: a
#: rank-deficient active Jacobian (the paper's experiment before: joint 4 at nodes 12 and 13 of
#: the optimum, two singular values of 2e-16).
NCOMMON = NINNER - 2 * NJ
NPOINT = NCOMMON + NJ
#: rate rows of a node: linear jerk, angular jerk, torque rates
NRATES = 2 + NJ
#: names of the rows of an interior point and of a node, in their order in a stage's path rows
#: (as in the tray-level NLP, :data:`toptray.ocp.PATH_NAMES`, where the two have the same row):
#: the residuals of a solve are reported per name (:meth:`RobotOCP.residuals`)
COMMON_ROW_NAMES = ("line", "line", "lift", "tipping", "sliding", "torsion", "speed", "acceleration",
                    "angular_velocity", "angular_acceleration")
INNER_ROW_NAMES = COMMON_ROW_NAMES + ("joint_position",) * NJ + ("joint_velocity",) * NJ
NODE_ROW_NAMES = COMMON_ROW_NAMES + ("torque",) * NJ + ("jerk", "angular_jerk") + ("torque_rate",) * NJ
#: R is held on the line by equalities at the nodes and within this band [m] at the interior
#: points: equalities there would be linearly dependent to first order wherever the motion
#: starts or ends at rest (q - q_k ~ j t^3 / 6 makes both points give e.J j = 0) and nearly so on
#: short intervals, which makes the KKT system singular. 10 um, a tenth of the check's bound.
INNER_LINE_BAND = 1e-5
#: a level-tray NLP (``RobotOCP(level=True)``, a plan with ``tilt=False``) holds the tray normal's
#: horizontal components n_x, n_y at zero by equalities at the nodes and within this band at the
#: interior points and at the nodes 1 and K - 1 (as the line, :data:`INNER_LINE_BAND`, and for the
#: same reason: near rest the rows of neighbouring points are nearly dependent): 1e-5, a tilt of
#: 0.0006 deg, which moves the paper cylinder's centre of pressure by 0.01 % of its radius
LEVEL_BAND = 1e-5
#: the forms of a level NLP's rows (:meth:`RobotOCP.constraint_bounds`; the tries of
#: :data:`toptray.planners.robot_optimal.LEVEL_TRIES` after the tries of a start that failed; a
#: tilting NLP has the first two for its line rows, :data:`~toptray.planners.robot_optimal.TILTING_TRIES`):
#:
#: - "node equalities" (the default): the line and level rows as above;
#: - "node bands": the line and level rows of every node within INNER_LINE_BAND and LEVEL_BAND,
#:   as at the interior points, instead of equalities (the end rows stay equalities). An
#:   interval that shrinks to its lower bound makes the rows of its end node nearly repeat those
#:   of its start node, and the active Jacobian nearly rank deficient. Found on a 2 cm line with
#:   a 3 mm x 5 cm cylinder, where every try ran to the 600-iteration cap and the plan failed
#:   after 163 s: its optimum has no cruise, the cruise intervals and the ramps beside them
#:   shrank to 8.9e-5 s (against 0.022 s for the others), and after 150 iterations the line and
#:   level rows of their end nodes had multipliers of 2e8, alternating in sign, with IPOPT's
#:   Hessian regularization at 1e12. Banding only those nodes was not enough: on a 2 cm line
#:   with a 13 mm x 0.24 m cylinder it converged, with the acceleration intervals shrunk
#:   instead, and its tightening round failed on their nodes (multipliers 1e7). Measured as the
#:   first try: 8 of 8 lines converged on it (that one 2.1 s, optimal; before failed after
#:   107 s; three more short lines 1.9-4.6 s against 28-163 s); not the default because on the
#:   robot map's 16 reachable level plans it took 130 s against 100 s (the 0.2 m x line 539
#:   iterations against 106);
#: - "relaxed": every level row but the fixed first node's within LEVEL_RELAXED_BAND.
LEVEL_ROWS = ("node equalities", "node bands", "relaxed")
#: the band [rad] of the level rows in their "relaxed" form (:data:`LEVEL_ROWS`), a tilt of at
#: most sqrt(2) 1e-4 rad = 0.008 deg. On the 2 cm line of "node bands" (3 mm x 5 cm) it
#: converged before that form was found: 86 + 11 iterations (4 s). Not the default: on the 0.5 m
#: x line it took 1245 iterations against 239
LEVEL_RELAXED_BAND = 1e-4
#: the rows a level-tray NLP appends to a stage's path rows: (n_x, n_y) at the node, then at each
#: interior point
LEVEL_ROW_NAMES = ("level", "level")


def free_line_nodes(K: int) -> tuple[int, int]:
    """The nodes without line equalities: 1 and K - 1, the ends of the jerk ramps that leave
    and reach rest. Such a ramp is short (on the paper's experiment 1.4 % of the other
    intervals), so with q_0 fixed the line rows of node 1 nearly repeat what the fixed start
    already implies (q_1 - q_0 = j h^3 / 6), and those of node K - 1 the final rows at node K:
    the optimum's multipliers of these rows were 1.6e6 and 1e5 on the paper's experiment (87 at
    most once they are dropped). The line still holds there: the interior points of the
    intervals on either side keep R within INNER_LINE_BAND, and the 1 kHz check judges.
    Measured on the robot map's 16 reachable lines (from the ready configuration, r = 8 mm):
    all 16 verified optimal either way; T* shorter on 15 of them (by up to 1.7 %, 0.6 % on
    average; one line 0.02 % longer), 198 -> 164 s of planning in all (the two maps run side by
    side); the largest 1 kHz line deviation of three of them unchanged (1.1-1.7e-5 m); the
    paper's experiment 129 -> 108 iterations."""
    return (1, K - 1)


#: jerk regularization: larger than the tray-level problem's, since the arm's self-motion and the
#: tray's rotation about its normal are flat directions of the time
REG_ROBOT = 1e-7


def compiled_function_names(interior: int, level: bool = False) -> tuple:
    """The stage functions a plan with compiled derivatives and ``interior`` points per interval
    evaluates as compiled code (in this order in the cache, all from one
    :func:`~toptray.stagewise.derivation_key`): the stage Hessian's parts (:func:`hessian_parts`) and the stage
    Jacobian, and the gaps' and path rows' own values, ``step`` and ``stage_path`` under the
    names ``stage_step`` and ``stage_rows``. IPOPT evaluates the constraints at every trial
    point and again with every Jacobian (the Jacobian function's first output); measured at a
    random point of the paper experiment's NLP, the constraints cost 0.28 ms compiled against
    0.70-0.79 ms evaluated by CasADi, with the same values bit for bit."""
    return tuple(f"stage_hess_{name}" for name in hessian_parts(interior, level)) + ("stage_jac", "stage_step", "stage_rows")


def hessian_parts(interior: int, level: bool = False) -> dict:
    """The stage Hessian's parts ({name: path rows}, :func:`stage_part_derivatives`): the node's
    rows but its Cartesian jerks (with the gaps: 152k instructions for the Panda), the node's two
    Cartesian jerk rows (third derivatives of the kinematics, 157k) and the interior points
    (151k). Whole (436k instructions), the stage Hessian's compiled code (4.3 MB) does not fit in
    a core's 2 MB L2 cache, and it is read from memory once per stage; each part's (1.5 MB at
    most), evaluated for all stages in turn, stays there. Measured on the paper's experiment
    (22 stages, two threads): the Hessian 6.2 -> 3.8 ms per call (medians of 15, interleaved;
    one stage after the other, :data:`COMPILED_THREADS`, 10.6 -> 4.3 ms).
    On the 20 reachable lines of bench_robot.py and the robot map, plan by plan interleaved: 19.7
    -> 18.6 ms per iteration, NLP time -6 %, 2146 -> 2132 iterations, T* +0.012 % on average
    (the sum rounds differently, and IPOPT's iterates part: the paper's experiment now takes 103
    iterations instead of 88, other lines fewer). In CasADi's virtual machine the parts cost 8 %
    more than the whole (22.5 against 20.9 ms), but the two ways of evaluating keep one
    definition, so that they give the same plan. A level-tray NLP (``level``) has a fourth part,
    its level rows (:data:`LEVEL_ROW_NAMES` per point, after all the others)."""
    n_path = NPOINT + NRATES + NINNER * interior
    parts = {"node": [*range(NPOINT), *range(NPOINT + 2, NPOINT + NRATES)], "jerk": list(range(NPOINT, NPOINT + 2)),
             "inner": list(range(NPOINT + NRATES, n_path))}
    if level:
        parts["level"] = list(range(n_path, n_path + len(LEVEL_ROW_NAMES) * (1 + interior)))
    return {k: v for k, v in parts.items() if v}


#: :func:`compiled_function_names` of the planner's default mesh (two interior points)
COMPILED_FUNCTIONS = compiled_function_names(2)
#: threads of the compiled stage functions' evaluation over the stages (CasADi's evaluation: 2).
#: One: on this 2-core machine a threaded map costs a thread start and a join per call, and the
#: second core is not always there (the machine is shared); measured on the paper's NLP,
#: medians of 15 x 20 calls, serial against two threads: the Hessian 3.5 against 2.8-4.4 ms, the
#: Jacobian 1.0 against 1.1-1.4 ms, the constraints 0.10 against 0.28-0.33 ms while both cores
#: were free, and 6.3-9.8 against 10.1-10.2 ms, 1.5-1.7 against 2.3-2.6 ms, 0.13-0.15 against
#: 0.45-0.49 ms while the machine was busy; whole plans (3 interleaved runs of 3) 15.1 against
#: 18.2 ms per iteration. (CasADi's virtual machine does gain from two threads: its stage
#: Hessian costs 22.5 ms on two and 42 ms on one.)
COMPILED_THREADS = 1


def robot_blocks(N: int, n_cruise: int) -> list[str]:
    return ["A0"] + ["A"] * N + ["A1"] + ["C"] * n_cruise + ["D0"] + ["D"] * N + ["D1"]


class RobotOCP:
    """The transcribed robot-level NLP for one robot model and mesh shape."""

    def __init__(self, robot, N: int = 15, interior: int = 2, n_cruise: int = 4, solver: str = "ipopt", options: tuple = (),
                 derivatives: str = "stagewise", level: bool = False):
        if derivatives not in ("stagewise", "compiled", "cached", "auto"):
            raise ValueError(f"unknown derivatives {derivatives!r}")
        t0 = time.perf_counter()
        self.robot, self.N, self.interior, self.n_cruise, self.solver_name = robot, N, interior, n_cruise, solver
        self.level = bool(level)
        self.derivatives = derivatives
        self.blocks = robot_blocks(N, n_cruise)
        K = self.K = len(self.blocks)
        lim = robot.limits
        arm = robot.without_object()  # the object's dynamics enter through parameters, below
        fns = robot_functions(arm.model, arm.tray_frame)
        self.backend = fns["backend"]
        frame = fns["frame"]

        P = ca.SX.sym("P", NP)
        prm = dict(zip(PARAMS, ca.vertsplit(P)))
        xsc = np.concatenate([np.ones(NJ), lim.velocity, lim.acceleration, [1.0]])
        usc = np.concatenate([lim.jerk, [1.0]])
        self.xsc, self.usc = xsc, usc
        h_ref = prm["h_ref"]
        xsc_s = ca.vertcat(ca.DM(xsc[:-1]), h_ref)
        usc_s = ca.vertcat(ca.DM(usc[:-1]), h_ref)

        q, dq, ddq = (ca.SX.sym(n, NJ) for n in ("q", "dq", "ddq"))
        pos, R, vel, omega, acc, alpha = frame(q, dq, ddq)
        body = Cylinder.symbolic(prm["radius"], prm["height"], prm["friction"])
        inertia_com = prm["mass"] * ca.diag(ca.vertcat(*body.gyration_sq))
        com = ca.vertcat(0, 0, body.com_height)
        tau = fns["rnea_load"](q, dq, ddq, prm["mass"], com, inertia_com)
        p0 = ca.vertcat(prm["p0x"], prm["p0y"], prm["p0z"])
        e1 = ca.vertcat(prm["e1x"], prm["e1y"], prm["e1z"])
        e2 = ca.vertcat(prm["e2x"], prm["e2y"], prm["e2z"])
        st = contact_state(body, R, omega, alpha, acc, margin=prm["margin"], min_normal_fraction=prm["min_normal"])
        common = ca.vertcat(
            ca.dot(e1, pos - p0), ca.dot(e2, pos - p0), st.lift, st.tipping, st.sliding, st.torsion,
            1 - ca.sumsqr(vel) / prm["v_max"] ** 2, 1 - ca.sumsqr(acc) / prm["a_max"] ** 2,
            1 - ca.sumsqr(omega) / prm["w_max"] ** 2, 1 - ca.sumsqr(alpha) / prm["alpha_max"] ** 2,
        )
        inner = ca.Function("inner", [q, dq, ddq, P], [ca.vertcat(common, q, dq / lim.velocity)])
        # at the nodes also the torques and the rates: directional derivatives along (q', q'', j)
        jerk = ca.SX.sym("j", NJ)
        z, dz = ca.vertcat(q, dq, ddq), ca.vertcat(dq, ddq, jerk)
        jerk_lin, jerk_ang, dtau = ca.jtimes(acc, z, dz), ca.jtimes(alpha, z, dz), ca.jtimes(tau, z, dz)
        node = ca.Function("node", [q, dq, ddq, jerk, P], [ca.vertcat(
            common, tau / (lim.torque * prm["torque_scale"]),
            1 - ca.sumsqr(jerk_lin) / prm["j_max"] ** 2, 1 - ca.sumsqr(jerk_ang) / prm["jr_max"] ** 2,
            dtau / (lim.torque_rate * prm["rate_scale"]),
        )])

        xs, us = ca.SX.sym("x", NXS), ca.SX.sym("u", NUS)
        x, u = xs * xsc_s, us * usc_s
        qq, vv, aa, h = x[:NJ], x[NJ:2 * NJ], x[2 * NJ:3 * NJ], x[-1]
        jj = u[:NJ]

        def advance(tau_):
            return (qq + tau_ * (vv + tau_ * (aa / 2 + tau_ * jj / 6)), vv + tau_ * (aa + tau_ * jj / 2), aa + tau_ * jj)

        qn, vn, an = advance(h)
        step = ca.Function("step", [xs, us, P], [ca.vertcat(qn, vn, an, h + u[-1]) / xsc_s])
        # final rows: R at the end point, the tray level (normal's x and y components zero)
        p_end, R_end, *_ = frame(qq, vv, aa)
        final = ca.Function("final", [xs, P], [ca.vertcat(p_end, R_end[0, 2], R_end[1, 2])])
        pts, q_points = [node(qq, vv, aa, jj, P)], [qq]
        for i in range(1, interior + 1):
            qi, vi, ai = advance(h * i / (interior + 1))
            pts.append(inner(qi, vi, ai, P))
            q_points.append(qi)
        if self.level:
            # the tray normal's horizontal components (R's third column: the tray's z axis in the
            # world) at the node and the interior points
            normal_xy = ca.Function("normal_xy", [q], [ca.vertcat(R[0, 2], R[1, 2])])
            pts += [normal_xy(qp) for qp in q_points]
        stage_path = ca.Function("stage_path", [xs, us, P], [ca.vertcat(*pts)])
        self.n_level = len(LEVEL_ROW_NAMES) * (1 + interior) if self.level else 0
        self.n_path = NPOINT + NRATES + NINNER * interior + self.n_level
        assert len(INNER_ROW_NAMES) == NINNER and len(NODE_ROW_NAMES) == NPOINT + NRATES

        # The compiled stage functions (derivatives "compiled", or "cached" if they are in the
        # cache): None where CasADi evaluates them
        self.hessian_parts = parts = hessian_parts(interior, self.level)
        lib = self._compiled_stage_functions(step, stage_path) if solver == "ipopt" else None
        if derivatives == "cached":
            self.derivatives = "stagewise" if lib is None else "compiled"
        threads = 2 if lib is None else COMPILED_THREADS
        # The NLP is an MX graph of calls to the per-stage SX functions, mapped over the stages:
        # their derivatives are generated once and evaluated for all stages in one call (an SX
        # expansion of the whole NLP takes ~50 s to build for the Panda). fatrop's structure
        # detection needs the per-stage calls written out.
        P = ca.MX.sym("P", NP)
        stride = NXS + NUS
        self.nw = K * stride + NXS
        wv = ca.MX.sym("w", self.nw)
        xi = np.array([k * stride + np.arange(NXS) for k in range(K + 1)])
        ui = np.array([k * stride + NXS + np.arange(NUS) for k in range(K)])
        eq = ([True] * NXS + [False] * self.n_path) * K
        if solver == "fatrop":
            Xs = [wv[xi[k]] for k in range(K + 1)]
            Us = [wv[ui[k]] for k in range(K)]
            g = []
            for k in range(K):
                g += [Xs[k + 1] - step(Xs[k], Us[k], P), stage_path(Xs[k], Us[k], P)]
            G = ca.vertcat(*g)
            XK = Xs[K]
        else:
            step_fn, path_fn = (step, stage_path) if lib is None else (lib["stage_step"], lib["stage_rows"])
            G, XK = mapped_constraints(step_fn, path_fn, wv, P, K, threads)
        G = ca.vertcat(G, final(XK, P))
        eq += [True] * 5
        hs = wv[xi[:K, -1]]
        js = wv[ui[:, :NJ].ravel()]
        f = ca.sum1(hs) + REG_ROBOT * ca.sumsqr(js)
        nlp = {"x": wv, "p": P, "f": f, "g": G}
        self.ng = nlp["g"].shape[0]
        self._eq = np.array(eq)
        self._deadline = IterationDeadline(self.nw, self.ng, NP)
        if solver == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                    "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": ROBOT_MAX_ITER, "ipopt.mu_strategy": "adaptive",
                    "ipopt.adaptive_mu_globalization": "kkt-error",
                    # converged to the tolerance or failed, never IPOPT's "acceptable" level
                    "ipopt.acceptable_iter": 0,
                    # stops a solve between iterations at the plan's time limit (solve(time_left=...))
                    "iteration_callback": self._deadline,
                    # no multipliers of the parameters: CasADi could not derive them through the
                    # compiled stage functions either, which have no derivatives of their own
                    **NO_PARAMETER_MULTIPLIERS}
            if derivatives != "auto":
                if lib is not None:
                    d = {**final_derivatives(final), "stage_jac": lib["stage_jac"],
                         "stage_hess": tuple(lib[f"stage_hess_{name}"] for name in parts)}
                else:
                    d = stage_derivatives(step, stage_path, final, REG_ROBOT, parts)
                opts["hess_lag"] = stagewise_hessian(d, K, threads)
                opts["jac_g"] = stagewise_jacobian(d, K, wv, P, G, threads)
        elif solver == "fatrop":
            opts = {"structure_detection": "auto", "equality": [bool(e) for e in eq], "print_time": False,
                    "fatrop.print_level": 0, "fatrop.tol": 1e-8, "fatrop.max_iter": 1000}
        else:
            raise ValueError(f"unknown solver {solver!r}")
        opts.update(dict(options))
        self._nlp, self._opts = nlp, opts
        self.solver = ca.nlpsol("robot_ocp", solver, nlp, opts)
        self._warm_solver = None
        stride = NXS + NUS
        self._xi = np.array([k * stride + np.arange(NXS) for k in range(K + 1)])
        self._ui = np.array([k * stride + NXS + np.arange(NUS) for k in range(K)])
        stage_names = ("dynamics_scaled",) * NXS + NODE_ROW_NAMES + INNER_ROW_NAMES * interior + \
            LEVEL_ROW_NAMES * (self.n_level // len(LEVEL_ROW_NAMES))
        self.row_names = np.array(stage_names * K + ("end_position",) * 3 + ("end_level",) * 2)
        assert self.row_names.size == self.ng
        self._row_groups = {str(name): np.flatnonzero(self.row_names == name) for name in dict.fromkeys(self.row_names)}
        self._gap_rows = self._row_groups["dynamics_scaled"]
        self.build_time = time.perf_counter() - t0

    def _compiled_stage_functions(self, step, stage_path) -> dict | None:
        """The stage functions of :data:`COMPILED_FUNCTIONS` as compiled code, by name: compiled
        into the cache first with derivatives "compiled", loaded only if all are cached with
        "cached", else None. Their stage Hessian and Jacobian are derived (0.3 s) only if they
        have to be compiled."""
        parts = self.hessian_parts

        def build():
            d = stage_part_derivatives(step, stage_path, REG_ROBOT, parts)
            return [*d["stage_hess"], d["stage_jac"], renamed(step, "stage_step"), renamed(stage_path, "stage_rows")]

        return stage_library(list(compiled_function_names(self.interior, self.level)),
                             derivation_key(step, stage_path, REG_ROBOT, parts), self.derivatives, build)

    @property
    def warm_solver(self):
        """IPOPT with the primal-dual warm start (see :attr:`toptray.ocp.TrayOCP.warm_solver`)."""
        if self._warm_solver is None:
            self._warm_solver = solver_variant("robot_ocp_warm", self._nlp, self._opts,
                                               {**ROBOT_WARM_START_OPTIONS, "ipopt.max_iter": ROBOT_WARM_MAX_ITER})
        return self._warm_solver

    # ------------------------------------------------------------------ data of one solve
    def params(self, task, start, margin, limits, torque_scale, h_ref, rate_scale: float = 1.0) -> np.ndarray:
        """Parameter vector (:data:`PARAMS`): the line from ``start`` [m], the object, the
        contact ``margin``, the Cartesian ``limits``, the torque and torque-rate limits times
        ``torque_scale`` and ``rate_scale`` (the planner's tightening) and the time unit
        ``h_ref`` [s] of the interval lengths."""
        u = task.direction
        a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(u, a)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        b = task.body
        return np.array([*start, *e1, *e2, b.radius, b.height, b.friction, b.mass, margin, max(margin, task.min_normal_fraction),
                         limits.velocity, limits.acceleration, limits.jerk, limits.angular_velocity,
                         limits.angular_acceleration, limits.angular_jerk, torque_scale, rate_scale, h_ref])

    def scale_vector(self, h_ref: float) -> np.ndarray:
        xsc, usc = self.xsc.copy(), self.usc.copy()
        xsc[-1], usc[-1] = h_ref, h_ref
        return self.pack(np.tile(xsc, (self.K + 1, 1)), np.tile(usc, (self.K, 1)))

    def pack(self, X, U) -> np.ndarray:
        w = np.empty(self.nw)
        w[self._xi.ravel()] = np.asarray(X).ravel()
        w[self._ui.ravel()] = np.asarray(U).ravel()
        return w

    def bounds(self, q0, ramp_max: float, velocity_scale: float = 1.0, position_margin=0.0, min_interval: float = 0.0):
        """(lbx, ubx): joint limits (velocity limits times ``velocity_scale``, position ranges
        shrunk by ``position_margin`` [rad] per joint), rest at both ends, q(0) = q0, ramp
        intervals at most ``ramp_max`` [s], every interval at least ``min_interval`` [s]."""
        lim = self.robot.limits
        inf = np.inf
        pm = np.broadcast_to(position_margin, (NJ,))
        x_lo = np.concatenate([lim.position_min + pm, -lim.velocity * velocity_scale, -lim.acceleration, [min_interval]])
        x_hi = np.concatenate([lim.position_max - pm, lim.velocity * velocity_scale, lim.acceleration, [inf]])
        lbx, ubx = np.empty(self.nw), np.empty(self.nw)
        for k in range(self.K + 1):
            lbx[self._xi[k]], ubx[self._xi[k]] = x_lo, x_hi
        for k, blk in enumerate(self.blocks):
            last = k + 1 < self.K and self.blocks[k + 1] != blk
            u_hi = np.concatenate([lim.jerk, [inf if last else 0.0]])
            lbx[self._ui[k]], ubx[self._ui[k]] = -u_hi, u_hi
            if blk in ("A0", "A1", "D0", "D1"):
                ubx[self._xi[k][-1]] = ramp_max
        first, last_ = self._xi[0], self._xi[self.K]
        lbx[first[:NJ]] = ubx[first[:NJ]] = q0
        lbx[first[NJ:3 * NJ]] = ubx[first[NJ:3 * NJ]] = 0.0
        lbx[last_[NJ:3 * NJ]] = ubx[last_[NJ:3 * NJ]] = 0.0
        return lbx, ubx

    def constraint_bounds(self, end_position, velocity_scale: float = 1.0, position_margin=0.0,
                          level_rows: str = LEVEL_ROWS[0]):
        """(lbg, ubg) of the rows; ``level_rows``: the form of a level NLP's line and level rows
        (:data:`LEVEL_ROWS`), or of a tilting NLP's line rows (its first two forms)."""
        if level_rows not in LEVEL_ROWS or (level_rows == "relaxed" and not self.level):
            raise ValueError(f"level rows {level_rows!r} for a {'level' if self.level else 'tilting'} NLP")
        lim = self.robot.limits
        inf = np.inf
        d = INNER_LINE_BAND
        vs, pm = velocity_scale, np.broadcast_to(position_margin, (NJ,))
        lo_in = np.concatenate([[-d, -d], np.zeros(8), lim.position_min + pm, -vs * np.ones(NJ)])
        hi_in = np.concatenate([[d, d], np.full(8, inf), lim.position_max - pm, vs * np.ones(NJ)])
        lo_pt = np.concatenate([[0.0, 0.0], lo_in[2:NCOMMON], -np.ones(NJ), [0.0, 0.0], -np.ones(NJ)])
        hi_pt = np.concatenate([[0.0, 0.0], hi_in[2:NCOMMON], np.ones(NJ), [inf, inf], np.ones(NJ)])
        # level rows (level NLP): equalities at the node, LEVEL_BAND at the interior points (the
        # relaxed form: its band at the nodes too)
        b = LEVEL_RELAXED_BAND if level_rows == "relaxed" else LEVEL_BAND
        node_b = b if level_rows == "relaxed" else 0.0
        lo_lv = np.concatenate([[-node_b, -node_b], np.full(self.n_level - 2, -b)]) if self.level else np.zeros(0)
        hi_lv = np.concatenate([[node_b, node_b], np.full(self.n_level - 2, b)]) if self.level else np.zeros(0)
        stage_lo = np.concatenate([np.zeros(NXS), lo_pt, np.tile(lo_in, self.interior), lo_lv])
        stage_hi = np.concatenate([np.zeros(NXS), hi_pt, np.tile(hi_in, self.interior), hi_lv])
        end = np.concatenate([end_position, [0.0, 0.0]])
        lbg = np.concatenate([np.tile(stage_lo, self.K), end])
        ubg = np.concatenate([np.tile(stage_hi, self.K), end])
        # the first node is fixed (q_0 given): its line rows are constant and would make the
        # constraint Jacobian rank deficient (equalities with zero rows); for the nodes 1 and
        # K - 1 see free_line_nodes
        rows = NXS + self.n_path
        for k in (0, *free_line_nodes(self.K)):
            lbg[k * rows + NXS:k * rows + NXS + 2], ubg[k * rows + NXS:k * rows + NXS + 2] = -inf, inf
        if self.level:  # the node's level rows: free at the fixed first node, the band at nodes 1 and K - 1
            first = rows - self.n_level
            lbg[first:first + 2], ubg[first:first + 2] = -inf, inf
            for k in free_line_nodes(self.K):
                lbg[k * rows + first:k * rows + first + 2], ubg[k * rows + first:k * rows + first + 2] = -b, b
        if level_rows == "node bands":  # every node's line (and level) rows as bands (the first node's stay free)
            for k in range(1, self.K):
                line = slice(k * rows + NXS, k * rows + NXS + 2)
                lbg[line], ubg[line] = np.minimum(lbg[line], -d), np.maximum(ubg[line], d)
                if self.level:
                    level = slice(k * rows + first, k * rows + first + 2)
                    lbg[level], ubg[level] = np.minimum(lbg[level], -b), np.maximum(ubg[level], b)
        return lbg, ubg

    def attempt_solver(self, attempt: str):
        """The IPOPT solver of a try of :data:`ROBOT_ATTEMPTS` (built on first use)."""
        if attempt not in ROBOT_ATTEMPTS:
            raise ValueError(f"unknown attempt {attempt!r}")
        if attempt == "kkt-error":
            return self.solver
        solvers = self.__dict__.setdefault("_attempt_solvers", {})
        if attempt not in solvers:
            solvers[attempt] = solver_variant("robot_ocp_" + attempt.replace("-", "_"), self._nlp, self._opts,
                                              ROBOT_ATTEMPTS[attempt])
        return solvers[attempt]

    def residuals(self, g, lbg, ubg) -> dict:
        """The largest violation max(lbg - g, g - ubg, 0) of the constraint rows ``g`` of a
        solve, per row name (:data:`NODE_ROW_NAMES`, :data:`INNER_ROW_NAMES`; the gaps
        "dynamics_scaled", the final rows "end_position" [m] and "end_level"), in the units of the
        rows: the scaled states' for the gaps, metres for the line and the end point, radians for
        the joint positions, the dimensionless forms of the contact conditions and of the limits
        (1 - |v|^2 / v_max^2, tau / tau_max, ...) elsewhere. NaN where g is not finite."""
        g = np.asarray(g, dtype=float)
        excess = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        excess[~np.isfinite(g)] = np.nan
        return {name: float(np.max(excess[rows])) for name, rows in self._row_groups.items()}

    def solve(self, params, lbx, ubx, end_position, w0, lam=None, velocity_scale: float = 1.0,
              attempt: str = "kkt-error", position_margin=0.0, time_left: float = np.inf,
              level_rows: str = LEVEL_ROWS[0]):
        """Solve from the physical guess w0, with the primal-dual warm start of
        :attr:`warm_solver` if multipliers ``lam`` are given, else with the solver of
        ``attempt`` (:meth:`attempt_solver`); ``time_left`` [s]: IPOPT stops between two
        iterations once it has passed (status :data:`~toptray.deadline.TIME_UP_STATUS`, the last
        iterate kept); ``level_rows``: see :meth:`constraint_bounds`. Returns a dict with X, U,
        status and statistics."""
        h_ref = params[-1]
        sc = self.scale_vector(h_ref)
        lbg, ubg = self.constraint_bounds(end_position, velocity_scale, position_margin, level_rows)
        warm = lam is not None
        solver = self.warm_solver if warm else self.attempt_solver(attempt)
        with self._deadline.within(time_left):
            w, gval, lam_x, lam_g, _, stats, wall = scaled_solve(solver, w0, lbx, ubx, sc, params, lbg, ubg,
                                                                 lam if warm else None)
        return {
            "X": w[self._xi], "U": w[self._ui], "w": w, "success": converged(stats),
            "status": str(stats.get("return_status", "unknown")), "iterations": iterations(stats),
            "solve_time": wall, "lam": (lam_x, lam_g),
            "dynamics_residual": float(np.max(np.abs(gval[self._gap_rows]))),
            "residuals": self.residuals(gval, lbg, ubg),
        }


@functools.lru_cache(maxsize=4)
def get_robot_ocp(tray_offset: float, N: int, interior: int, n_cruise: int, solver: str, derivatives: str = "stagewise",
                  level: bool = False):
    """The robot NLP for the Panda with the tray at ``tray_offset`` [m], a shape, a way of
    evaluating the derivatives and whether the tray is kept level (see :class:`RobotOCP`); the
    object is a parameter, so one NLP serves every object."""
    from .panda import load_panda

    return RobotOCP(load_panda(None, tray_offset), N, interior, n_cruise, solver, derivatives=derivatives, level=level)
