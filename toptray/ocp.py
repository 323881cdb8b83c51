r"""The tray-level time-optimal control problem, transcribed for CasADi's NLP solvers.

Problem. Move the base centre R along a line of elevation theta from rest to rest over a
distance p in minimum time T, with the tray level at both ends:

.. math::

    \min_{T, j(\cdot)} T \quad\text{s.t.}\quad
    \dddot s = j_s,\ \dddot\varphi = j_\varphi,\ \dddot\psi = j_\psi, \quad
    g_{contact}(s, \varphi, \psi, \dots) \ge 0, \quad |\dot s| \le v_{max},\ \dots

States (9): progress s [m] along the line and its two derivatives; the lean phi about the
horizontal axis k normal to the line's vertical plane and the roll psi about the line's
horizontal direction e (R = Rot(k, phi) Rot(e, psi), see :mod:`toptray.trajectory`), each with
two derivatives. Inputs (3): the jerks. The problem is posed in a canonical frame (line in the
x-z plane, k = y, e = x); a cylinder's contact conditions do not change under a rotation about
the vertical, so the solution holds for any horizontal heading.

Transcription and mesh. N intervals, jerk constant on each, each interval with its *own*
duration h_k >= 0 (T = sum h_k). With constant jerk the states are exact cubics on each
interval, so collocation of any order >= 3 integrates the chain exactly; the collocation
condition reduces to the continuity of these cubics at the nodes, which is what is imposed
(``x_{k+1} = F(x_k, j_k, h_k)``, exact). The free interval lengths are what makes the
time-optimal structure representable: the optimal jerk is bang-bang with switching times that
no fixed grid hits (for the level tray the jerk phases last a_acc / j_max = 0.14 ms inside a
1.5 s motion), and a cruise can be one long interval (the "cruise" block between the phases:
``middle`` equal intervals, one by default, a true cruise unless :meth:`TrayOCP.bounds` frees
it; :func:`split_middle` carries a solution onto more of them). The contact conditions (from
:mod:`toptray.physics`, the same code evaluated on CasADi symbols: no lift, centre of pressure
in the disc, friction cone, torsion), the angular limits (norms of omega, alpha and d alpha/dt)
and the speed limit are imposed at every node and at ``interior`` equally spaced points inside
every interval; acceleration and jerk limits are exact bounds (acceleration is linear on an
interval). Feasibility between those points is established afterwards on the 1 kHz samples
(:mod:`toptray.planners.optimal` tightens and re-solves if needed).

Variables are ordered stage-wise, ``[x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N]`` with
u_k = (j_s, j_phi, j_psi, h_k), and the constraints of stage k are the gap
``x_{k+1} - F(x_k, u_k)`` followed by its path constraints: the order fatrop needs, with the
free time carried by the per-stage controls h_k (the objective sum h_k is stage-separable).

The NLP is built once per shape (N, interior points, solver) and reused: the task enters only
through parameters and bounds. IPOPT gets the Lagrangian's Hessian assembled from one stage's
Hessian (:func:`toptray.stagewise.stagewise_hessian`; block diagonal in the stage-wise order),
the same values as CasADi's Hessian of the whole NLP, which CasADi would derive when the solver
is built: building the NLP takes 0.25-0.28 s instead of 0.48 s at N = 15 (0.13-0.16 s instead
of 0.23-0.24 s at N = 6), and ``toptray plan`` 0.64-0.67 s instead of 0.92-0.97 s in all; the
iterates are the same (48 tray-level tasks: every round's iterations and T* to the last digit).
Without the parameters' multipliers (:data:`NO_PARAMETER_MULTIPLIERS`) the build takes about
0.13 s at N = 15.

With ``derivatives="compiled"`` (``plan_optimal(compile=True)``) the NLP is instead an MX graph
of four stage functions compiled to C (:data:`COMPILED_TRAY_FUNCTIONS`, :mod:`toptray.compiled`),
mapped over the stages, with the stage-wise Jacobian (:func:`toptray.stagewise.stagewise_jacobian`)
in place of CasADi's Jacobian of the whole SX graph: the same values bit for bit (tested at
random points), so the same iterates, about 15 % less NLP time.
"""

from __future__ import annotations

import contextlib
import functools
import io
import sys
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .compiled import CompileError, renamed, stage_library
from .deadline import DeadlineExceeded, IterationDeadline, call_with_deadline
from .linear_solver import ipopt_options as linear_solver_options
from .linear_solver import ldl_library
from .linear_solver import resolve as resolve_linear_solver
from .model import Cylinder, Task
from .physics import contact_state
from .stagewise import (derivation_key, final_derivatives, mapped_constraints, no_final_rows, stage_derivatives,
                        stagewise_hessian, stagewise_jacobian)

NX = 9  # motion states: (s, s', s''), (phi, phi', phi''), (psi, psi', psi'')
NXS, NUS = NX + 1, 4  # stage state (motion, interval length h), stage input (3 jerks, dh)
#: parameter vector layout
PARAMS = ("distance", "cos_theta", "sin_theta", "radius", "height", "friction", "margin", "min_normal",
          "v_max", "w_max", "alpha_max", "jr_max", "a_max", "j_max", "h_ref",
          "scale_v", "scale_a", "scale_j", "scale_w", "scale_alpha", "scale_jr")
NP = len(PARAMS)
#: names of the path constraints evaluated at every point (>= 0 safe)
PATH_NAMES = ("lift", "tipping", "sliding", "torsion", "angular_velocity", "angular_acceleration", "angular_jerk", "speed")
NPATH = len(PATH_NAMES)
#: weight of the jerk regularization relative to the time (in units of h_ref)
REG = 1e-9
#: how far [scaled units] the primal-dual warm start moves the previous optimum's variables,
#: slacks and multipliers into their bounds: a tightening round changes the contact margin by
#: about 0.15 %, so the previous optimum is nearly feasible and nearly optimal. Measured on 48
#: tasks (6 lines, r = 3-10 mm, h = 0.15-0.3 m): 41 warm rounds took 644 iterations with 1e-8,
#: 502 with 1e-10, the same T* (to 1e-9 relative); the paper's experiment 7 -> 3 (1e-12: 4).
WARM_START_PUSH = 1e-10
#: IPOPT options of the primal-dual warm start (re-solves from a previous optimum)
WARM_START_OPTIONS = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-6,
    "ipopt.warm_start_bound_push": WARM_START_PUSH,
    "ipopt.warm_start_bound_frac": WARM_START_PUSH,
    "ipopt.warm_start_slack_bound_push": WARM_START_PUSH,
    "ipopt.warm_start_slack_bound_frac": WARM_START_PUSH,
    "ipopt.warm_start_mult_bound_push": WARM_START_PUSH,
}
#: IPOPT options of the last try of a failed start (see :attr:`TrayOCP.robust_solver`)
ROBUST_OPTIONS = {"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 0.1}
#: IPOPT's "acceptable" termination, set for the quasi-Newton tries to detect their stall near
#: an optimum: feasible (1e-6), complementary (1e-6), the scaled KKT error below 1e-3 and the
#: objective changing by less than 1e-7 relative for 10 iterations in a row. Limited-memory BFGS
#: can crawl along a flat valley there (the paper's experiment at N = 20: from iteration 35 to
#: the cap of 300 the objective fell by 2e-7 relative, the dual infeasibility stayed 1.8e-4).
#: Such an acceptable point is polished by the exact-Hessian warm start
#: (:data:`toptray.planners.optimal.STALL_POLISH`), never returned as it is.
STALL_ACCEPTABLE = {
    "ipopt.acceptable_tol": 1e-3,
    "ipopt.acceptable_constr_viol_tol": 1e-6,
    "ipopt.acceptable_compl_inf_tol": 1e-6,
    "ipopt.acceptable_obj_change_tol": 1e-7,
    "ipopt.acceptable_iter": 10,
}
#: iteration cap of each quasi-Newton try of a start: most converging quasi-Newton solves took
#: under 300 iterations on a grid of 48 tasks (see :meth:`TrayOCP.attempt_solver`)
QUASI_NEWTON_MAX_ITER = 300
_LBFGS = {
    "ipopt.hessian_approximation": "limited-memory",
    "ipopt.limited_memory_aug_solver": "extended",
    "ipopt.max_iter": QUASI_NEWTON_MAX_ITER,
    **STALL_ACCEPTABLE,
}
#: the tries of one start, in order, and the IPOPT options each changes (see
#: :meth:`TrayOCP.attempt_solver`); a try is made only when the ones before it failed
ATTEMPTS = {
    # limited-memory BFGS, the barrier update globalized by the KKT error
    "quasi-newton": {**_LBFGS, "ipopt.adaptive_mu_globalization": "kkt-error"},
    # limited-memory BFGS, IPOPT's default globalization (objective-constraint filter)
    "quasi-newton-filter": dict(_LBFGS),
    # the exact Hessian (TrayOCP.solver)
    "newton": {},
    # the exact Hessian, monotone barrier update from mu_init 0.1 (TrayOCP.robust_solver)
    "monotone": ROBUST_OPTIONS,
}
#: tries made only where asked (:meth:`TrayOCP.attempt_solver`), not in the order of ATTEMPTS:
#: "quasi-newton-near" is a try from a converged optimum of a relaxed problem (the free-middle
#: re-solve, :func:`toptray.planners.optimal.plan_optimal`; its first try until 2026-12-24, now
#: the fallback of "newton-near", below): IPOPT pushes the
#: starting point only 1e-6 (relative) into its bounds instead of 1e-2, so the solve begins
#: next to that optimum. Measured on 12 lines from the true-cruise optimum (one free middle
#: interval; the NLP optima, before the 1 kHz check): with 1e-6 the
#: paper's experiment 74 iterations to -0.288 % (IPOPT's default push: 35 + 86 after a stall,
#: to -0.121 %), 0.5 m at +28.6 deg -0.338 % (-0.143 %), 0.8 m at -28.6 deg -0.294 %
#: (-0.218 %), the same optimum on the other 9; 1e-5 and 1e-7 were worse on 3 and 4 of them.
#: "newton-near" is the first try of the free-middle re-solve: the exact Hessian with the
#: monotone barrier update from NEWTON_NEAR_MU_INIT, pushed 1e-6 into the bounds as above, at
#: most NEWTON_NEAR_MAX_ITER iterations; should it fail, "quasi-newton-near" follows
#: (NEAR_FALLBACK), then the tries of ATTEMPTS. Measured (2026-12-24, compiled, toptray's LDLT)
#: against "quasi-newton-near" first: the paper's experiment 53 iterations to 1.26813 s, no
#: tightening round, instead of 66 + 14 to 1.26867 s (the default plan's NLP 0.071 against
#: 0.145 s); on 88 tasks (48 grid, 40 random with seed 12; see docs/measurements.md), NLP time
#: in all against 24.7 s, and the tries that reached the cap, by cap: 60: 24.2 s, 65 at the cap;
#: 100: 21.6 s, 37; 150: 21.8 s, 23; 200: 20.5 s, 12; 300: 21.3 s, 6; 500: 21.1 s, 2 (the
#: successes took 31-476 iterations); with 200 all 88 optimal, T* +0.002 % on average (-0.08 %
#: to +0.08 %). mu_init 1e-6 and 1e-4 (cap 100) gave 22.5 and 22.0 s; the adaptive barrier
#: (kkt-error) 26.5 s. Without the cap and the fallback the release property profile found a
#: plan that ran out of its iteration budget (0.43 m along x, r = 1 mm, h = 0.43 m, mu 1.05,
#: v_max 0.26 m/s); with them that task's try stops at the cap and "quasi-newton-near" makes the
#: same plan as before
NEWTON_NEAR_MU_INIT = 1e-5
NEWTON_NEAR_MAX_ITER = 200
NEAR_ATTEMPTS = {
    "quasi-newton-near": {**_LBFGS, "ipopt.adaptive_mu_globalization": "kkt-error",
                          "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6},
    "newton-near": {"ipopt.mu_strategy": "monotone", "ipopt.mu_init": NEWTON_NEAR_MU_INIT,
                    "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6, "ipopt.max_iter": NEWTON_NEAR_MAX_ITER},
}
#: the try made after a failed near try, before those of ATTEMPTS
NEAR_FALLBACK = {"newton-near": "quasi-newton-near"}
#: the tries whose IPOPT solves use the LDLᵀ's variant that predicts the inertia of an
#: iteration's unperturbed KKT matrix (:data:`toptray.linear_solver.PREDICT_FLAGS`; with
#: toptray's LDLᵀ only, and where that variant builds). Measured (2026-12-24, compiled): the paper
#: experiment's "newton-near" 53 -> 44 iterations, the default plan's NLP 59 -> 54 ms, the same
#: T* (1.268131 s); on the 88 tasks of NEAR_ATTEMPTS NLP 18.0 -> 16.6 s (median ratio 0.93),
#: 22689 -> 22340 iterations, all optimal, T* within -0.001 % and +0.019 %. For every
#: exact-Hessian try and warm start instead: 18.0 -> 18.5 s, 24124 iterations (the true-cruise
#: warm starts' iterations scattered, up to a 1000-iteration cap where they had taken 45)
PREDICTED_INERTIA_TRIES = ("newton-near",)
#: the tries with the monotone barrier update (their rounds say so: ``barrier``)
MONOTONE_TRIES = ("monotone", "newton-near")


def exact_phase_layout(switches, T: float, N: int, ramp_max: float = np.inf):
    """A phase's block layout (r0, h, r1) -- a ramp r0, N equal intervals h and a ramp r1, with
    r0 + N h + r1 = T [s] -- whose nodes carry every jerk switch of a plan's phase (times
    ``switches`` in (0, T) from the phase start, at most two: an S-curve's phase), with both
    ramps in [0, ``ramp_max``]; of the layouts that do, the one whose shorter ramp is longest.
    None if there is none (or no switch: then every layout carries the plan exactly).

    With switches s_1 < s_2 on the nodes k_1 < k_2 (counted from the end of the first ramp),
    h = (s_2 - s_1) / (k_2 - k_1), r0 = s_1 - k_1 h, r1 = T - s_2 - (N - k_2) h; with one switch
    s on node k, h is free within the interval that keeps both ramps in range (its midpoint is
    taken)."""
    s = np.sort(np.asarray(switches, dtype=float))
    eps = 1e-12 * T
    best, score = None, -np.inf

    def consider(r0, h, r1):
        nonlocal best, score
        if h > 0 and -eps <= r0 <= ramp_max + eps and -eps <= r1 <= ramp_max + eps and min(r0, r1) > score:
            best, score = (max(r0, 0.0), h, max(r1, 0.0)), min(r0, r1)

    if s.size == 1:
        for k in range(N + 1):
            lo, hi = 0.0, np.inf  # h with r0 = s - k h and r1 = T - s - (N - k) h in [0, ramp_max]
            for n, rest in ((k, s[0]), (N - k, T - s[0])):
                if n == 0:
                    if not (-eps <= rest <= ramp_max + eps):
                        lo, hi = 1.0, 0.0
                else:
                    lo, hi = max(lo, (rest - ramp_max) / n), min(hi, rest / n)
            if lo < hi and np.isfinite(hi):
                h = 0.5 * (lo + hi)
                consider(s[0] - k * h, h, T - s[0] - (N - k) * h)
    elif s.size == 2:
        for k1 in range(N):
            for k2 in range(k1 + 1, N + 1):
                h = (s[1] - s[0]) / (k2 - k1)
                consider(s[0] - k1 * h, h, T - s[1] - (N - k2) * h)
    return best


@dataclass(frozen=True)
class MotionScales:
    """Typical magnitudes of the motion [SI units], the units of the NLP's scaled variables:
    line speed, acceleration and jerk; tilt rate, angular acceleration and angular jerk.

    The limits are the default. :meth:`from_plan` takes the quantities named in
    :data:`PLAN_SCALED` from the warm-start plan instead. Measured on the paper's experiment
    (IPOPT iterations of the first solve, T*; r = 8 mm | r = 4 mm): all from the limits
    113, 1.26983 s | 268, 1.36472 s; all six from the plan 53, 1.26983 s | 344, 1.39458 s (a
    worse local optimum); only the angular acceleration from the plan 64, 1.26983 s | 107,
    1.36381 s. The angular acceleration limit is far above what the plan uses (the tilt is
    bounded by the tipping and rate limits), so its variables were of size 1e-1 of their unit."""

    v: float
    a: float
    j: float
    w: float
    alpha: float
    jr: float

    #: the quantities :meth:`from_plan` takes from the plan (see the class docstring)
    PLAN_SCALED = ("alpha",)

    @classmethod
    def of_limits(cls, limits) -> "MotionScales":
        return cls(limits.velocity, limits.acceleration, limits.jerk, limits.angular_velocity,
                   limits.angular_acceleration, limits.angular_jerk)

    @classmethod
    def from_plan(cls, progress, lean, limits, floor: float = 1e-2, quantities: tuple = PLAN_SCALED) -> "MotionScales":
        """The limits, except for the ``quantities`` (default :data:`PLAN_SCALED`): the peaks of
        a plan's line motion ``progress`` and tilt ``lean`` (JerkSegments), at most the limit. A
        peak below ``floor`` times its limit (a level or nearly level tray, ``lean`` None) says
        nothing about the optimum's size: the limit is used instead."""
        lim = cls.of_limits(limits)

        def peak(sig, order, bound):
            if sig is None or sig.jerk.size == 0:
                return bound
            value = float(np.max(np.abs({1: sig.v, 2: sig.a, 3: sig.jerk}[order])))
            return min(value, bound) if value >= floor * bound else bound

        plan = {"v": (progress, 1), "a": (progress, 2), "j": (progress, 3), "w": (lean, 1), "alpha": (lean, 2),
                "jr": (lean, 3)}
        return cls(**{k: peak(*plan[k], getattr(lim, k)) if k in quantities else getattr(lim, k) for k in plan})


def _scale_entries(prm: dict) -> tuple[list, list]:
    """Scale factors of the state and input, x = x_scaled * xsc and u = u_scaled * usc, from the
    named parameters ``prm`` (CasADi symbols or numbers)."""
    xsc = [prm["distance"], prm["scale_v"], prm["scale_a"], 1, prm["scale_w"], prm["scale_alpha"],
           1, prm["scale_w"], prm["scale_alpha"], prm["h_ref"]]
    usc = [prm["scale_j"], prm["scale_jr"], prm["scale_jr"], prm["h_ref"]]
    return xsc, usc


def _scales(P):
    """:func:`_scale_entries` of the symbolic parameter vector, as CasADi column vectors."""
    xsc, usc = _scale_entries(dict(zip(PARAMS, ca.vertsplit(P))))
    return ca.vertcat(*xsc), ca.vertcat(*usc)


def scales(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_scale_entries` of a numeric parameter vector."""
    xsc, usc = _scale_entries(dict(zip(PARAMS, params)))
    return np.array(xsc, dtype=float), np.array(usc, dtype=float)


def _chain_step(x, jerk, tau) -> list:
    """The 9 motion states after tau [s] with constant jerk (exact cubics) for the three chains,
    from states ``x`` and ``jerk`` indexable by chain (CasADi symbols, or numpy arrays over
    intervals)."""
    out = []
    for i in range(3):
        p, v, a = x[3 * i], x[3 * i + 1], x[3 * i + 2]
        j = jerk[i]
        out += [
            p + tau * (v + tau * (a / 2 + tau * j / 6)),
            v + tau * (a + tau * j / 2),
            a + tau * j,
        ]
    return out


def _poly(x, jerk, tau):
    """State after tau [s] with constant jerk (exact cubic), for the three chains."""
    return ca.vertcat(*_chain_step(x, jerk, tau))


def _path(x, jerk, P):
    """Path constraint margins (>= 0 safe) at one point; see PATH_NAMES."""
    prm = dict(zip(PARAMS, ca.vertsplit(P)))
    s, v, a, phi, dphi, ddphi, psi, dpsi, ddpsi = ca.vertsplit(x)
    _, jphi, jpsi = ca.vertsplit(jerk)
    cf, sf, cp, sp = ca.cos(phi), ca.sin(phi), ca.cos(psi), ca.sin(psi)
    R1 = ca.vertcat(ca.horzcat(cf, 0, sf), ca.horzcat(0, 1, 0), ca.horzcat(-sf, 0, cf))  # Rot(y, phi)
    R2 = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cp, -sp), ca.horzcat(0, sp, cp))  # Rot(x, psi)
    R = ca.mtimes(R1, R2)
    k = ca.vertcat(0, 1, 0)
    w = ca.vertcat(cf, 0, -sf)  # Rot(k, phi) e
    kxw = ca.vertcat(-sf, 0, -cf)
    omega = dphi * k + dpsi * w
    alpha = ddphi * k + ddpsi * w + dphi * dpsi * kxw
    accel = a * ca.vertcat(prm["cos_theta"], 0, prm["sin_theta"])
    body = Cylinder.symbolic(prm["radius"], prm["height"], prm["friction"])
    st = contact_state(body, R, omega, alpha, accel, margin=prm["margin"], min_normal_fraction=prm["min_normal"])
    ang_v = 1 - (dphi**2 + dpsi**2) / prm["w_max"] ** 2
    ang_a = 1 - (ddphi**2 + ddpsi**2 + (dphi * dpsi) ** 2) / prm["alpha_max"] ** 2
    ang_j = 1 - (jphi**2 + (jpsi - dpsi * dphi**2) ** 2 + (2 * ddpsi * dphi + dpsi * ddphi) ** 2) / prm["jr_max"] ** 2
    speed = 1 - (v / prm["v_max"]) ** 2
    return ca.vertcat(st.lift, st.tipping, st.sliding, st.torsion, ang_v, ang_a, ang_j, speed)


#: nlpsol's options for derivative functions and the names under which a built solver has them
DERIVATIVES = {"hess_lag": "nlp_hess_l", "jac_g": "nlp_jac_g", "grad_f": "nlp_grad_f"}
#: nlpsol's options for no multipliers of the parameters (lam_p; nothing uses them): CasADi
#: otherwise derives the gradient of the whole NLP's Lagrangian in x and p when a solver is built
#: (about half of the build: 0.30 -> 0.13 s for the tray-level NLP at N = 15) and evaluates it
#: after each solve; the solve and its other outputs (x, f, g, lam_x, lam_g: IPOPT's) are the same
NO_PARAMETER_MULTIPLIERS = {"calc_lam_p": False, "no_nlp_grad": True}


def solver_variant(name: str, nlp: dict, opts: dict, extra: dict):
    """An IPOPT solver for the same NLP with some options changed (the primal-dual warm start,
    a fallback barrier strategy)."""
    merged = dict(opts)
    merged.update(extra)
    return ca.nlpsol(name, "ipopt", nlp, merged)


#: Wall-clock deadline of one fatrop solve [s], enforced by :mod:`toptray.deadline`:
#: healthy solves of the tray-level NLP took at most 7.3 s (N = 6, 2500 iterations); fatrop
#: can stall inside an iteration, where its own max_iter never triggers.
FATROP_DEADLINE = 60.0
#: the shortest deadline given to a fatrop solve [s], however little of the time limit is left:
#: the forked child needs a few milliseconds before fatrop's first iteration
MIN_FATROP_DEADLINE = 0.1


def fatrop_deadline(time_left: float) -> float:
    """Deadline [s] of one fatrop solve with ``time_left`` seconds of the plan's time limit."""
    return max(MIN_FATROP_DEADLINE, min(FATROP_DEADLINE, time_left))


#: IPOPT iterations between two looks at the plan's time limit in a tray-level solve
#: (:class:`toptray.deadline.IterationDeadline`): a look costs about 80 us against about 3.6 ms
#: an iteration (measured on the paper's experiment, first solve, medians of 41: +1.7-2 % NLP time
#: when every iteration looks, within the noise (-0.2 %) when every 10th does), so a running solve
#: overshoots the limit by at most 10 iterations (~40 ms)
DEADLINE_CHECK_STEP = 10
#: IPOPT's own wall-time cap of one solve [s] (checked between its iterations): the slowest
#: healthy tray-level solve measured took 8.8 s (N = 30, cold, 335 iterations).
SOLVE_WALL_TIME = 60.0
#: IPOPT's iteration cap of one tray-level solve: most solves take under 400 iterations; 3000
#: let a hopeless solve run 47 s. Known cost (release property profile): a steep downward line
#: with a very slender object needed 1513 iterations for its optimum; at this cap the plan
#: falls back to the level-tray optimum, which :mod:`toptray.planners.optimal` labels FEASIBLE
#: (not shown optimal) unless the tilted problem converges from it.
MAX_ITER = 1000


#: CasADi's warning when the equalities and the fixed variables (lbx = ubx) together outnumber
#: the variables: a false alarm for these NLPs, whose fixed variables IPOPT removes (its
#: fixed_variable_treatment make_parameter). It appears on every level-tray solve (the tilt
#: states fixed to zero: 673 "equalities" for 500 variables at N = 15).
FIXED_VARIABLE_WARNING = "NLP is overconstrained"


@contextlib.contextmanager
def without_fixed_variable_warning():
    """Pass on everything CasADi writes to ``sys.stderr`` inside the block except the lines of
    :data:`FIXED_VARIABLE_WARNING`."""
    buf, real = io.StringIO(), sys.stderr
    try:
        with contextlib.redirect_stderr(buf):
            yield
    finally:
        kept = [line for line in buf.getvalue().splitlines(keepends=True) if FIXED_VARIABLE_WARNING not in line]
        if kept:
            real.write("".join(kept))


#: IPOPT's status for a point that meets only its "acceptable" tolerances. CasADi counts it as a
#: success; toptray does not (:func:`converged`)
ACCEPTABLE_STATUS = "Solved_To_Acceptable_Level"


def converged(stats: dict) -> bool:
    """Whether a solve converged to its stated tolerances: CasADi's ``success`` flag, except for
    IPOPT's :data:`ACCEPTABLE_STATUS`. IPOPT returns that status not only through its acceptable
    termination (``acceptable_iter``, off but for the quasi-Newton tries' stall test) but also
    when the step computation or the restoration phase fails at a point within its acceptable
    tolerances (KKT error 1e-6 by default): such a point is not an optimum to the stated
    tolerance. Seen on the robot NLP: a first solve of the paper's experiment ended so after
    190 iterations."""
    return bool(stats.get("success", False)) and stats.get("return_status") != ACCEPTABLE_STATUS


#: IPOPT return statuses of a solve that stopped before its first iteration (its options or
#: problem rejected): CasADi's ``iter_count`` is then not set, and reads as whatever was in
#: memory (seen: 10878976 with ``linear_solver ma27`` and no HSL library)
NOT_STARTED_STATUSES = ("Invalid_Option", "Invalid_Problem_Definition", "Not_Enough_Degrees_Of_Freedom",
                        "Insufficient_Memory")


def iterations(stats: dict) -> int:
    """The iterations of a solve from the solver's ``stats``: ``iter_count``, 0 for a solve that
    stopped before iterating (:data:`NOT_STARTED_STATUSES`), -1 where the stats have none (a
    crashed or killed solve)."""
    if stats.get("return_status") in NOT_STARTED_STATUSES:
        return 0
    return int(stats.get("iter_count", -1))


def scaled_solve(solver, w0, lbx, ubx, sc, params, lbg, ubg, lam=None, deadline=None):
    """Call ``solver`` on the scaled variables (physical = scaled * ``sc``) from the physical
    guess ``w0`` clipped to its bounds; ``lam`` = (lam_x, lam_g) of a previous solve, if any;
    ``deadline`` [s]: run in a forked child and give up after that long (a NaN solution with
    return status "deadline exceeded" or "solver crashed: ...").
    Returns (physical w, g, lam_x, lam_g, objective, solver stats, wall time [s])."""
    args = dict(x0=np.clip(w0, lbx, ubx) / sc, p=params, lbx=lbx / sc, ubx=ubx / sc, lbg=lbg, ubg=ubg)
    if lam is not None:
        args.update(lam_x0=lam[0], lam_g0=lam[1])

    def call():
        with without_fixed_variable_warning():
            sol = solver(**args)
        return ({k: np.array(sol[k]).ravel() for k in ("x", "g", "lam_x", "lam_g")}, float(sol["f"]),
                dict(solver.stats()))

    t0 = time.perf_counter()
    try:
        out, f, stats = call() if deadline is None else call_with_deadline(call, deadline)
    except (DeadlineExceeded, RuntimeError) as exc:
        status = "deadline exceeded" if isinstance(exc, DeadlineExceeded) else f"solver crashed: {exc}"
        nan = np.full(w0.size, np.nan)
        out = {"x": nan, "g": np.full(lbg.size, np.nan), "lam_x": nan, "lam_g": np.full(lbg.size, np.nan)}
        f, stats = np.nan, {"success": False, "return_status": status, "iter_count": -1}
    wall = time.perf_counter() - t0
    return out["x"] * sc, out["g"], out["lam_x"], out["lam_g"], f, stats, wall


@dataclass
class RawSolution:
    """Solver output: stage states X (K+1, 10), inputs U (K, 4), status and statistics."""

    X: np.ndarray
    U: np.ndarray
    success: bool
    return_status: str
    iterations: int
    solve_time: float
    objective: float
    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    residuals: dict


def stage_blocks(N: int, middle: int = 1) -> list[str]:
    """Block of every interval: a jerk ramp, N equal intervals and a jerk ramp for the
    acceleration (A) and deceleration (D) phases, with ``middle`` equal intervals (the "cruise"
    block) between them."""
    return ["A0"] + ["A"] * N + ["A1"] + ["cruise"] * middle + ["D0"] + ["D"] * N + ["D1"]


class TrayOCP:
    """The transcribed NLP for one shape (see the module docstring). Build with :func:`get_ocp`.

    Stage k has the state (9 motion states, h_k) and the input (3 jerks, dh_k); interval k lasts
    h_k and h_{k+1} = h_k + dh_k, with dh_k fixed to 0 inside a block, so that the intervals of
    a block are equal and every block has its own free length.
    """

    def __init__(self, N: int, interior: int = 2, solver: str = "ipopt", options: tuple = (), derivatives: str = "sx",
                 middle: int = 1, linear_solver: str = "auto"):
        if solver not in ("ipopt", "fatrop"):
            raise ValueError(f"unknown solver {solver!r}")
        if derivatives not in ("sx", "compiled", "auto", "cached"):
            raise ValueError(f"unknown derivatives {derivatives!r}")
        self.N, self.interior, self.solver_name, self.middle = N, interior, solver, middle
        #: the linear solver asked for (:data:`toptray.linear_solver.LINEAR_SOLVERS`) and the one
        #: IPOPT uses, "ldl" or "mumps" (fatrop: None, it has its own)
        self.linear_solver_request = linear_solver
        ldl = resolve_linear_solver(linear_solver) if solver == "ipopt" else None
        self.linear_solver = ("ldl" if ldl is not None else "mumps") if solver == "ipopt" else None
        self.blocks = stage_blocks(N, middle)
        K = self.K = len(self.blocks)
        t0 = time.perf_counter()
        xs = ca.SX.sym("x", NXS)  # scaled stage state (motion, h)
        us = ca.SX.sym("u", NUS)  # scaled stage input (jerks, dh)
        P = ca.SX.sym("P", NP)
        xsc, usc = _scales(P)
        x, u = xs * xsc, us * usc
        jerk, h = u[:3], x[NX]
        step = ca.Function("step", [xs, us, P], [ca.vertcat(_poly(x[:NX], jerk, h), h + u[3]) / xsc])
        pts = [_path(x[:NX], jerk, P)]
        for i in range(1, interior + 1):
            pts.append(_path(_poly(x[:NX], jerk, h * i / (interior + 1)), jerk, P))
        stage_path = ca.Function("stage_path", [xs, us, P], [ca.vertcat(*pts)])
        self.n_path = NPATH * (interior + 1)

        final = no_final_rows(NXS, NP)
        # the compiled stage functions (derivatives "compiled"; "auto" where the compiler works;
        # "cached" if they are in the cache), None where CasADi evaluates the NLP
        lib = _compiled_stage_functions(step, stage_path, derivatives) if solver == "ipopt" else None
        self.derivatives = "sx" if lib is None else "compiled"
        self.nw = K * (NXS + NUS) + NXS
        eq = ([True] * NXS + [False] * self.n_path) * K
        if lib is None:
            Xs = [ca.SX.sym(f"x{k}", NXS) for k in range(K + 1)]
            Us = [ca.SX.sym(f"u{k}", NUS) for k in range(K)]
            w, g = [], []
            for k in range(K):
                w += [Xs[k], Us[k]]
                g += [Xs[k + 1] - step(Xs[k], Us[k], P), stage_path(Xs[k], Us[k], P)]
            w.append(Xs[K])
            # time (in units of h_ref) plus a tiny jerk regularization against flat directions
            # (intervals of zero length); it moves T* by O(REG) relative
            f = ca.sum1(ca.vertcat(*[Xs[k][NX] for k in range(K)])) + REG * ca.sumsqr(ca.vertcat(*[Us[k][:3] for k in range(K)]))
            nlp = {"x": ca.vertcat(*w), "p": P, "f": f, "g": ca.vertcat(*g)}
        else:
            # the same NLP as an MX graph of the compiled stage functions, mapped over the stages
            # (the same values bit for bit: tests/test_compiled_tray.py)
            stride = NXS + NUS
            wv, Pv = ca.MX.sym("w", self.nw), ca.MX.sym("p", NP)
            G, _ = mapped_constraints(lib["tray_stage_step"], lib["tray_stage_rows"], wv, Pv, K)
            hs = ca.vertcat(*[wv[k * stride + NX] for k in range(K)])
            js = ca.vertcat(*[wv[k * stride + NXS + i] for k in range(K) for i in range(3)])
            nlp = {"x": wv, "p": Pv, "f": ca.sum1(hs) + REG * ca.sumsqr(js), "g": G}
        self.ng = nlp["g"].shape[0]
        self._eq = np.array(eq)
        self._deadline = IterationDeadline(self.nw, self.ng, NP)
        if solver == "ipopt":
            opts = {
                "ipopt.print_level": 0,
                "print_time": False,
                "ipopt.sb": "yes",
                "ipopt.tol": 1e-9,
                "ipopt.constr_viol_tol": 1e-9,
                "ipopt.max_iter": MAX_ITER,
                "ipopt.max_wall_time": SOLVE_WALL_TIME,
                # no "acceptable" termination (IPOPT's default: a KKT error of 1e-6 for 15
                # iterations): a solve converges to the tolerance above or fails; only the
                # quasi-Newton tries use it, to detect a stall (STALL_ACCEPTABLE)
                "ipopt.acceptable_iter": 0,
                "ipopt.mu_strategy": "adaptive",
                # stops a solve at the plan's time limit (solve(time_left=...))
                "iteration_callback": self._deadline,
                "iteration_callback_step": DEADLINE_CHECK_STEP,
                **NO_PARAMETER_MULTIPLIERS,
            }
        else:
            opts = {
                "structure_detection": "auto",
                "equality": [bool(e) for e in eq],
                "print_time": False,
                "fatrop.print_level": 0,
                "fatrop.tol": 1e-9,
                "fatrop.max_iter": 3000,
            }
        if solver == "ipopt" and lib is None:
            # the Lagrangian's Hessian from the stage functions (toptray.stagewise): the same
            # values as CasADi's Hessian of the whole NLP (bit for bit at random points) without
            # deriving that when the solver is built (see the module docstring)
            opts["hess_lag"] = stagewise_hessian(stage_derivatives(step, stage_path, final, REG), K)
        elif solver == "ipopt":
            # the compiled stage Hessian and Jacobian, one stage after the other
            # (toptray.robot.ocp.COMPILED_THREADS); the Jacobian of the whole SX NLP has the same
            # values bit for bit (tests/test_compiled_tray.py)
            d = {**final_derivatives(final), "stage_hess": lib["tray_stage_hess"], "stage_jac": lib["tray_stage_jac"]}
            opts["hess_lag"] = stagewise_hessian(d, K, 1)
            opts["jac_g"] = stagewise_jacobian(d, K, nlp["x"], nlp["p"], nlp["g"], 1)
        opts.update(dict(options))
        self.solver = ca.nlpsol("tray_ocp", solver, nlp, opts)
        if solver == "ipopt":
            # the variants (warm start, tries) reuse this solver's derivative functions instead
            # of generating them again from the NLP: 0.35 s less per variant at N = 15, the same
            # iterates
            opts = {**opts, **{key: self.solver.get_function(name) for key, name in DERIVATIVES.items()}}
            # the linear solver: toptray's LDLT for every variant (the quasi-Newton tries, the
            # warm starts, the monotone try, the near tries), MUMPS for the exact-Hessian try with the adaptive
            # barrier ("newton", this solver): from the cold guess of the paper's experiment that
            # try took 244 (N = 6) and 290 (N = 15) iterations with MUMPS and failed with the LDLT
            # (1000-iteration cap, restoration failure), whatever its regularization
            # (toptray.linear_solver)
            opts.update(linear_solver_options(ldl))
        self._nlp, self._opts = nlp, opts
        self._warm_solver = self._robust_solver = None
        self._predicting_library = None  # (predicts_inertia: its path, or False where it does not build)
        self._attempt_solvers = {"newton": self.solver}
        if solver == "ipopt":
            self.attempt_solver(next(iter(ATTEMPTS)))  # the first try of every start: built with the NLP
        self.build_time = time.perf_counter() - t0
        stride = NXS + NUS
        self._xi = np.array([k * stride + np.arange(NXS) for k in range(K + 1)])
        self._ui = np.array([k * stride + NXS + np.arange(NUS) for k in range(K)])
        rows = NXS + self.n_path
        self._gap_rows = np.concatenate([k * rows + np.arange(NXS) for k in range(K)])
        self._path_rows = np.concatenate([k * rows + NXS + np.arange(self.n_path) for k in range(K)])

    @property
    def n_variables(self) -> int:
        return self.nw

    def params(self, task: Task, margin: float, limits, h_ref: float, scale: MotionScales | None = None) -> np.ndarray:
        """Parameter vector for ``task`` with the contact ``margin`` and limits used for planning;
        ``h_ref`` [s] is the time unit of the interval lengths (about the phase time / N),
        ``scale`` the units of the other scaled variables (default: the limits)."""
        theta = task.elevation
        b = task.body
        sc = scale if scale is not None else MotionScales.of_limits(limits)
        return np.array([
            task.distance, np.cos(theta), np.sin(theta), b.radius, b.height, b.friction, margin,
            max(margin, task.min_normal_fraction), limits.velocity, limits.angular_velocity,
            limits.angular_acceleration, limits.angular_jerk, limits.acceleration, limits.jerk, h_ref,
            sc.v, sc.a, sc.j, sc.w, sc.alpha, sc.jr,
        ])

    def bounds(self, task: Task, limits, tilt: bool = True, roll: bool = True, ramp_max: float = np.inf,
               free_middle: bool = False):
        """(lbx, ubx) of the stage-wise variables (physical units) for a rest-to-rest move.

        The middle ("cruise") interval starts (and so runs) with zero acceleration and zero tilt
        rates, so that its constant-velocity, constant-tilt motion is checked exactly at one
        point -- a *true cruise*. That is a restriction of the problem: every plan then passes
        through a state with zero acceleration and zero tilt rates. With ``free_middle`` it is an
        ordinary interval (its jerks within the limits, its starting rates free, its contact
        conditions checked at its node and interior points like every other interval's), so the
        tray may keep rotating and the acceleration keep changing between the two phases. Ramp
        intervals are at most ``ramp_max`` [s] long."""
        inf = np.inf
        phi_max = np.radians(80.0) if tilt else 0.0
        psi_max = np.radians(80.0) if (tilt and roll) else 0.0
        w_, al_, jr_ = limits.angular_velocity, limits.angular_acceleration, limits.angular_jerk
        w_phi = (w_, al_) if tilt else (0.0, 0.0)
        w_psi = (w_, al_) if (tilt and roll) else (0.0, 0.0)
        x_hi = np.array([inf, limits.velocity, limits.acceleration, phi_max, *w_phi, psi_max, *w_psi, inf])
        x_lo = -x_hi
        x_lo[NX] = 0.0  # h >= 0
        lbx, ubx = np.empty(self.nw), np.empty(self.nw)
        for k in range(self.K + 1):
            lbx[self._xi[k]], ubx[self._xi[k]] = x_lo, x_hi
        for k, blk in enumerate(self.blocks):
            last_of_block = k + 1 < self.K and self.blocks[k + 1] != blk
            u_hi = np.array([limits.jerk, jr_ if tilt else 0.0, jr_ if (tilt and roll) else 0.0, inf if last_of_block else 0.0])
            if blk == "cruise" and not free_middle:
                u_hi[:3] = 0.0
            lbx[self._ui[k]], ubx[self._ui[k]] = -u_hi, u_hi
        for k, blk in enumerate(self.blocks):
            if blk in ("A0", "A1", "D0", "D1"):
                ubx[self._xi[k][NX]] = ramp_max
            if blk == "cruise" and not free_middle and self.blocks[k - 1] != "cruise":
                rates = self._xi[k][[2, 4, 5, 7, 8]]
                lbx[rates] = ubx[rates] = 0.0
        lbx[self._xi[0][:NX]] = ubx[self._xi[0][:NX]] = 0.0
        end = np.zeros(NX)
        end[0] = task.distance
        lbx[self._xi[self.K][:NX]] = ubx[self._xi[self.K][:NX]] = end
        return lbx, ubx

    def constraint_bounds(self):
        lbg = np.zeros(self.ng)
        ubg = np.where(self._eq, 0.0, np.inf)
        return lbg, ubg

    def scale_vector(self, params) -> np.ndarray:
        """Physical = scaled * this, for the stage-wise variable vector."""
        xsc, usc = scales(params)
        return self.pack(np.tile(xsc, (self.K + 1, 1)), np.tile(usc, (self.K, 1)))

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Stage-wise vector from states X (K+1, 10) and inputs U (K, 4)."""
        w = np.empty(self.nw)
        for k in range(self.K + 1):
            w[self._xi[k]] = X[k]
        for k in range(self.K):
            w[self._ui[k]] = U[k]
        return w

    def guess(self, progress, lean, phase_times, ramps, ramp_max: float = np.inf,
              exact: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Initial states and inputs from signals s(t), phi(t) (JerkSegments), the durations
        (t_acc, t_cruise, t_dec) of a plan's phases and the lengths (acceleration, deceleration)
        of the jerk ramps at the ends of each phase.

        ``exact`` (a level tray, ``lean`` None): where :func:`exact_phase_layout` finds a phase
        layout with the plan's jerk switches on its nodes and ramps of at most ``ramp_max`` [s]
        (the bound of :meth:`bounds`), use it, so that the guess is the plan itself (see
        :meth:`gap_residual`); otherwise, and for the other phases, ramps of the given lengths
        (at most a quarter of the phase) and N equal intervals."""
        t_acc, t_cruise, t_dec = phase_times
        lengths = []
        starts = (0.0, t_acc + t_cruise)
        for T, ramp, t0 in ((t_acc, ramps[0], starts[0]), (t_dec, ramps[1], starts[1])):
            layout = None
            if exact and lean is None:
                b = progress.breaks
                switches = b[(b > t0 + 1e-12 * T) & (b < t0 + T * (1 - 1e-12))] - t0
                layout = exact_phase_layout(switches, T, self.N, ramp_max)
            if layout is None:
                ramp = min(ramp, 0.25 * T)
                layout = (ramp, (T - 2 * ramp) / self.N, ramp)
            lengths.append(layout)
        h = ([lengths[0][0]] + [lengths[0][1]] * self.N + [lengths[0][2]] + [t_cruise / self.middle] * self.middle
             + [lengths[1][0]] + [lengths[1][1]] * self.N + [lengths[1][2]])
        h = np.array(h)
        t = np.concatenate([[0.0], np.cumsum(h)])
        X = np.zeros((self.K + 1, NXS))
        for i in range(3):
            X[:, i] = progress.evaluate(t, i)
            if lean is not None:
                X[:, 3 + i] = lean.evaluate(t, i)
        X[:-1, NX] = h
        X[-1, NX] = h[-1]
        U = np.zeros((self.K, NUS))
        with np.errstate(divide="ignore", invalid="ignore"):
            U[:, 0] = np.where(h > 0, np.diff(X[:, 2]) / h, 0.0)
            U[:, 1] = np.where(h > 0, np.diff(X[:, 5]) / h, 0.0)
        U[:, 3] = np.append(np.diff(h), 0.0)
        return X, U

    def gap_residual(self, X: np.ndarray, U: np.ndarray) -> float:
        """Largest collocation gap |x_{k+1} - F(x_k, u_k)| of a guess (states X, inputs U as from
        :meth:`guess`), each motion state relative to its largest magnitude along the guess: 0
        up to rounding when the guess is an exact polynomial trajectory on the mesh."""
        predicted = _chain_step(X[:-1, :NX].T, U[:, :3].T, X[:-1, NX])
        worst = 0.0
        for c, pred in enumerate(predicted):
            size = float(np.max(np.abs(X[:, c])))
            if size > 0:
                worst = max(worst, float(np.max(np.abs(X[1:, c] - pred))) / size)
        return worst

    @property
    def warm_solver(self):
        """The same NLP with IPOPT set up for a primal-dual warm start (a small initial barrier
        parameter and the previous solution's multipliers): for re-solves of a slightly changed
        problem, such as a tightening round. Built on first use; fatrop has no such mode and
        uses its ordinary solver."""
        if self._warm_solver is None:
            if self.solver_name != "ipopt":
                self._warm_solver = self.solver
            else:
                self._warm_solver = solver_variant("tray_ocp_warm", self._nlp, self._opts, WARM_START_OPTIONS)
        return self._warm_solver

    @property
    def robust_solver(self):
        """IPOPT with the monotone barrier update from mu_init 0.1: the second try of a start whose
        first solve did not converge (measured on a 1 m line 83 deg downwards, r = 1 mm,
        h = 0.24 m, v_max 0.06 m/s: the adaptive update stopped at the iteration cap from every
        start, the monotone one converged in 181 iterations). Built on first use."""
        if self._robust_solver is None:
            self._robust_solver = solver_variant("tray_ocp_robust", self._nlp, self._opts, ROBUST_OPTIONS) \
                if self.solver_name == "ipopt" else self.solver
        return self._robust_solver

    def attempt_solver(self, attempt: str):
        """The IPOPT solver of a try of :data:`ATTEMPTS` (built on first use; fatrop: its solver).

        Why limited-memory BFGS first: the time-optimal solution is nearly a vertex (about as
        many active constraints as free variables), so curvature matters little, while the exact
        Hessian is indefinite almost everywhere (IPOPT regularizes it, with extra factorizations,
        on most iterations) and its adaptive barrier update often drops mu early and then crawls.
        Measured on 48 tasks (6 lines, r = 3-10 mm, h = 0.15-0.3 m; first solve of the paper
        start): the exact Hessian took a median of 166 iterations and did not converge on 2
        tasks; BFGS with the KKT-error globalization a median of 57, 5 tasks not converged, 6
        more over 300 iterations; of those 11, BFGS with the filter globalization converged
        within 300 on 7, the exact Hessian on the other 4. The whole plans of this order of
        tries: median NLP time 0.27 s against 1.60 s with the exact Hessian alone, the optima
        0.08 % shorter on average (different local optima either way, from -3.6 % to +0.2 %);
        on 40 seeded random tasks (not used to choose the order) 0.42 s against 0.91 s, the
        optima 0.07 % longer on average (-0.9 % to +1.3 %)."""
        if self.solver_name != "ipopt":
            return self.solver
        tries = {**ATTEMPTS, **NEAR_ATTEMPTS}
        if attempt not in tries:
            raise ValueError(f"unknown attempt {attempt!r}")
        if attempt == "monotone":
            return self.robust_solver
        if attempt not in self._attempt_solvers:
            name = "tray_ocp_" + attempt.replace("-", "_")
            extra = dict(tries[attempt])
            if self.predicts_inertia(attempt):
                extra["ipopt.pardisolib"] = str(self._predicting_library)
            self._attempt_solvers[attempt] = solver_variant(name, self._nlp, self._opts, extra)
        return self._attempt_solvers[attempt]

    def predicts_inertia(self, attempt: str) -> bool:
        """Whether the try ``attempt``'s solves use the LDLᵀ's inertia-predicting variant
        (:data:`PREDICTED_INERTIA_TRIES`; IPOPT with toptray's LDLᵀ, where the variant builds)."""
        if attempt not in PREDICTED_INERTIA_TRIES or self.solver_name != "ipopt" or self.linear_solver != "ldl":
            return False
        if self._predicting_library is None:
            try:
                self._predicting_library = ldl_library(build=True, predict=True)
            except CompileError:
                self._predicting_library = False  # (MUMPS's or the plain LDLᵀ's inertia, as before)
        return bool(self._predicting_library)

    def solve(self, params, lbx, ubx, w0, lam_x0=None, lam_g0=None, attempt: str = "quasi-newton",
              time_left: float = np.inf) -> RawSolution:
        """Solve from the physical-unit guess ``w0`` within the physical bounds. Multipliers,
        if given (those of a previous solve of this OCP, in its scaled variables), select the
        primal-dual warm start of :attr:`warm_solver` (exact Hessian); otherwise ``attempt``
        (one of :data:`ATTEMPTS`) the solver of :meth:`attempt_solver`. ``time_left`` [s]: what
        is left of the plan's time limit; an IPOPT solve stops at it (looking every
        :data:`DEADLINE_CHECK_STEP` iterations; status :data:`~toptray.deadline.TIME_UP_STATUS`,
        the last iterate kept), a fatrop solve is killed at it (or at :data:`FATROP_DEADLINE`,
        whichever comes first; no iterate)."""
        lbg, ubg = self.constraint_bounds()
        sc = self.scale_vector(params)
        warm = lam_x0 is not None and lam_g0 is not None
        solver = self.warm_solver if warm else self.attempt_solver(attempt)
        with self._deadline.within(time_left):
            w, g, lam_x, lam_g, f, stats, wall = scaled_solve(
                solver, w0, lbx, ubx, sc, params, lbg, ubg, (lam_x0, lam_g0) if warm else None,
                fatrop_deadline(time_left) if self.solver_name == "fatrop" else None)
        X, U = w[self._xi], w[self._ui]
        path = g[self._path_rows].reshape(self.K, self.interior + 1, NPATH)
        residuals = {"dynamics_scaled": float(np.max(np.abs(g[self._gap_rows])))}
        for i, name in enumerate(PATH_NAMES):
            residuals[name] = float(max(0.0, -np.min(path[:, :, i])))
        status = stats.get("return_status", "unknown")
        return RawSolution(
            X, U, converged(stats), str(status), iterations(stats), wall,
            f, w, lam_x, lam_g, residuals,
        )


def split_middle(ocp, ocp_split, w: np.ndarray) -> np.ndarray:
    """The stage-wise vector ``w`` of ``ocp`` (one middle interval) on the mesh of ``ocp_split``
    (the same but ``ocp_split.middle`` middle intervals): the middle interval cut into equal
    parts, the states at the cuts integrated exactly with its jerks; the same trajectory."""
    X, U = w[ocp._xi], w[ocp._ui]
    c, M = ocp.blocks.index("cruise"), ocp_split.middle
    h = X[c, NX] / M
    cuts = np.array([np.concatenate([_chain_step(X[c, :NX], U[c, :3], i * h), [h]]) for i in range(M)])
    Xs = np.vstack([X[:c], cuts, X[c + 1:]])
    Ui = np.tile(U[c], (M, 1))
    Ui[:, 3] = 0.0
    Ui[-1, 3] = X[c + 1, NX] - h
    Us = np.vstack([U[:c], Ui, U[c + 1:]])
    Us[c - 1, 3] = h - X[c - 1, NX]
    return ocp_split.pack(Xs, Us)


#: the tray-level stage functions evaluated as compiled code (:mod:`toptray.compiled`) with
#: derivatives "compiled" or "cached": the stage Hessian and Jacobian, and the gaps' and path
#: rows' values. One set per number of interior points serves every mesh size N (compiling it
#: takes about 2.5 s). Measured on the paper's experiment (N = 15; medians of 300 calls): the
#: Jacobian 408 -> 130 us, the Hessian 1167 -> 244 us, the constraints 87 -> 94 us (the MX graph
#: around them); the plan's NLP time 0.103-0.107 -> 0.088-0.092 s (medians of 7, four interleaved
#: runs each), the same iterations and T* to the last digit
COMPILED_TRAY_FUNCTIONS = ("tray_stage_hess", "tray_stage_jac", "tray_stage_step", "tray_stage_rows")


def _compiled_stage_functions(step, stage_path, derivatives: str) -> dict | None:
    """The tray-level stage functions of :data:`COMPILED_TRAY_FUNCTIONS` as compiled code, by
    name: with ``derivatives`` "compiled" compiled into the cache first if needed, with "auto" the
    same where the system's compiler works (else None), with "cached" only if all are cached,
    else (and with "sx") None. Raises
    :class:`~toptray.compiled.CompileError` for "compiled" without a working compiler."""
    names = list(COMPILED_TRAY_FUNCTIONS)

    def build():
        d = stage_derivatives(step, stage_path, no_final_rows(NXS, NP), REG)
        return [renamed(d["stage_hess"], names[0]), renamed(d["stage_jac"], names[1]), renamed(step, names[2]),
                renamed(stage_path, names[3])]

    return stage_library(names, derivation_key(step, stage_path, REG),
                         "if-possible" if derivatives == "auto" else derivatives, build)


def get_ocp(N: int, interior: int = 2, solver: str = "ipopt", options: tuple = (), derivatives: str = "sx",
            middle: int = 1, linear_solver: str = "auto") -> TrayOCP:
    """The NLP for this shape, built once per process and reused across solves (``options``:
    extra solver options as a tuple of (key, value) pairs; ``derivatives``: "sx" CasADi's
    evaluation, "compiled" the stage functions as compiled C, compiled into the cache first if
    needed, "auto" the same where the system's C compiler works, else CasADi's, "cached" those if
    the cache has them, else CasADi's, :data:`COMPILED_TRAY_FUNCTIONS`;
    the same values either way, so the same plan; ``middle``: intervals between the phases;
    ``linear_solver``: IPOPT's, :data:`toptray.linear_solver.LINEAR_SOLVERS`, by default
    toptray's LDLᵀ where a C compiler builds it, see :func:`toptray.linear_solver.resolve`).
    The same NLP however the arguments are given (defaults left out or spelled out)."""
    return _cached_ocp(N, interior, solver, tuple(options), derivatives, middle, linear_solver)


@functools.lru_cache(maxsize=16)
def _cached_ocp(N, interior, solver, options, derivatives, middle, linear_solver) -> TrayOCP:
    return TrayOCP(N, interior, solver, options, derivatives, middle, linear_solver)


get_ocp.cache_clear = _cached_ocp.cache_clear  # (forget every NLP built)
