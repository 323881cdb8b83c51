r"""Planner ``paper``: the seed paper's method (rotation S-curve + translation from Eq. 2).

The paper (Chen et al., arXiv 2408.16420, Sec. II-B and Table 1) plans the tray rotation
first, with a jerk-limited S-curve, and then takes at every instant the largest translational
acceleration that the centre-of-pressure balance (Eq. 2) admits. Its text leaves much open;
this implementation resolves every point as follows.

1. **Sign of Eq. 2.** The translation uses the *physically correct* rear-edge limit
   (:mod:`toptray.planar`): Eq. 2 with alpha = -phi'', phi the lean towards the motion. A
   forward lean that is itself accelerating (phi'' > 0, the first half of Table 1's tilt)
   *lowers* the admissible acceleration; the paper's reading (alpha = +phi'') would overstate
   it by 2 I_R |phi''| / m and tip the object. The front-edge, friction and no-lift conditions
   and a_max are imposed as well (the paper's conditions (3)-(5) and "the object neither tips,
   slides nor lifts").
2. **Phases.** Table 1 describes the first half of the acceleration phase: the lean goes from 0
   to phi_rm with a rest-to-rest S-curve (jerk j_rm, angular acceleration alpha, angular velocity
   omega_rm), then is held at phi_rm while the acceleration is held at its maximum there. We
   complete it by symmetry: the second half is the first half mirrored in time (the tray returns
   level), so the acceleration profile is symmetric, the phase covers v T / 2 and reaches twice
   the velocity of its midpoint (conditions (4)-(5) of the paper, exactly). The deceleration
   phase is the acceleration phase of the reversed line (elevation -theta) run backwards in time:
   the tray leans backwards while braking and the front edge carries the load. A cruise at the
   peak velocity, tray level, fills the remaining distance ("the constant-velocity phase").
3. **Jerk of the translation.** Eq. 2 jumps to g r / (c cos theta - r sin theta) at t = 0; the
   translation takes the largest acceleration below the Eq. 2 limit whose slope stays within
   j_max (a lower envelope, ``a(t) = min_s a_hi(s) + j_max |t - s|``), computed on a grid with
   nodes at the rotation's switching times and at most 8 ms apart; between nodes the
   acceleration is linear. Within a rotation segment the limit is smooth; where it is convex
   the straight line between two nodes could pass above it, so both nodes are lowered by twice
   the excess measured at the interval's midpoint (which bounds a quadratic's excess). The
   plans meet |CoP|/r <= 1 + 1e-6 on their 1 kHz samples.
4. **Free choices.** The paper does not say how phi_rm is chosen, nor what to do when the
   angular acceleration alpha_rm alone tips the object (for the paper's cylinder
   g r m / I_R = 5.9 rad/s^2 < alpha_rm = 9 rad/s^2). Here a phase is built for a set of
   candidate (alpha, phi_rm) pairs, alpha in {1, 0.6, 0.4, 0.25, 0.15} alpha_rm and phi_rm in
   eight geometric steps from 0.03 to 1 times phi_cap (the lean beyond which the static limit
   stops growing or reaches a_max), then around the best pair of each phase (alpha x 0.8..1.25,
   phi_rm x 0.7..1.4); candidates whose Eq. 2 interval is empty or negative anywhere are
   dropped (this is how alpha is lowered). A phase to velocity v is the fastest candidate that does not
   overshoot v, extended by the hold; the no-tilt S-curve phase is always a candidate. The peak
   velocity is the one that minimises the total time with both phases fitting the distance.
   The choices are reported in ``info``.
5. **Lines without a vertical plane.** A vertical line has no lean direction that helps (the
   tangential force is zero): the plan is the level-tray S-curve, and ``info`` says so. The same
   holds wherever no tilting candidate beats the S-curve.

Every plan is therefore never slower than ``scurve`` for the same task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import GRAVITY, Task
from ..piecewise import JerkSegments
from ..planar import acceleration_bounds
from ..scurve import accel_phase_segments, rest_to_rest, symmetric_rest_to_rest_batch
from .scurve_planner import level_tray_limits, plan_scurve, trajectory_for

ALPHA_FRACTIONS = (1.0, 0.6, 0.4, 0.25, 0.15)
TILT_FRACTIONS = tuple(float(x) for x in np.geomspace(1.0, 0.03, 8))
REFINE_ALPHA = (0.8, 1.0, 1.25)
REFINE_TILT = (0.7, 1.0, 1.4)
GRID_STEP = 8e-3  # s, largest spacing of the acceleration grid
PHI_SCAN = np.linspace(0.0, 1.3, 261)  # rad, scan for phi_cap (up to 74 deg)
V_FRACTIONS = np.geomspace(1e-4, 1.0, 300)  # peak velocities tried, fractions of v_max


@dataclass
class TiltPhase:
    """Half of a tilting acceleration phase (tray 0 -> phi_rm) and what it yields.

    The full phase is: this half, a hold at (phi_rm, a_hold), this half mirrored in time.
    ``v_gain`` and ``duration`` are those of the full phase without hold.
    """

    alpha: float
    tilt: float
    lean_durations: np.ndarray
    lean_jerks: np.ndarray
    grid: np.ndarray
    accel: np.ndarray
    v_gain: float
    duration: float
    a_hold: float

    def time_to(self, v):
        """Phase duration to reach velocity v (inf where v < v_gain)."""
        v = np.asarray(v, dtype=float)
        return np.where(v >= self.v_gain, self.duration + (v - self.v_gain) / self.a_hold, np.inf)


def _segment_samples(durations: np.ndarray, jerks: np.ndarray, offset: float):
    """Samples of a batch of rest-to-rest lean profiles on the acceleration grid.

    ``durations``/``jerks``: (C, S) per candidate and segment. Every segment of positive length is
    split into n = max(2, ceil(d / GRID_STEP)) equal pieces, and the profile is sampled at
    fractions (k + offset) / n, k = 0..n-1, of each segment: offset 1 gives the grid nodes after
    t = 0, offset 0.5 the midpoints of the grid intervals. Returns (owner, t, phi, phi_dot,
    phi_ddot) with ``owner`` the candidate of each sample, candidate-major and time-ascending."""
    C, S = durations.shape
    # state at the start of each segment (exact integration of the jerks)
    a0, v0, x0, t0 = (np.zeros((C, S)) for _ in range(4))
    for k in range(1, S):
        d, j = durations[:, k - 1], jerks[:, k - 1]
        x0[:, k] = x0[:, k - 1] + d * (v0[:, k - 1] + d * (a0[:, k - 1] / 2 + d * j / 6))
        v0[:, k] = v0[:, k - 1] + d * (a0[:, k - 1] + d * j / 2)
        a0[:, k] = a0[:, k - 1] + d * j
        t0[:, k] = t0[:, k - 1] + d
    keep = durations.ravel() > 0
    d, j, x, v, a, t_start = (arr.ravel()[keep] for arr in (durations, jerks, x0, v0, a0, t0))
    seg_owner = np.repeat(np.arange(C), S)[keep]
    n = np.maximum(2, np.ceil(d / GRID_STEP).astype(int))
    seg = np.repeat(np.arange(d.size), n)
    first = np.concatenate([[0], np.cumsum(n)[:-1]])
    k = np.arange(seg.size) - first[seg]
    tau = d[seg] * (k + offset) / n[seg]
    j_, a_, v_ = j[seg], a[seg], v[seg]
    phi = x[seg] + tau * (v_ + tau * (a_ / 2 + tau * j_ / 6))
    phid = v_ + tau * (a_ + tau * j_ / 2)
    phidd = a_ + tau * j_
    return seg_owner[seg], t_start[seg] + tau, phi, phid, phidd


def _lower_envelope_batch(t, upper, starts, j):
    """Largest a(t) <= upper(t) with |da/dt| <= j on each candidate's grid,
    a(t) = min_s upper(s) + j |t - s| (forward and backward running minima); candidates are
    concatenated, ``starts`` the first index of each."""
    C = starts.size
    lengths = np.diff(np.append(starts, t.size))
    L = int(lengths.max())
    col = np.arange(t.size) - np.repeat(starts, lengths)
    row = np.repeat(np.arange(C), lengths)
    T = np.zeros((C, L))
    U = np.full((C, L), np.inf)
    T[row, col] = t
    U[row, col] = upper
    fwd = j * T + np.minimum.accumulate(U - j * T, axis=1)
    bwd = -j * T + np.minimum.accumulate((U + j * T)[:, ::-1], axis=1)[:, ::-1]
    return np.minimum(fwd, bwd)[row, col]


def tilt_cap(task: Task, theta: float) -> float:
    """phi_cap: the lean at which the static acceleration limit stops growing (or hits a_max)."""
    lo, hi = acceleration_bounds(task, theta, PHI_SCAN, 0.0, 0.0)
    hi = np.where(lo <= hi, hi, -np.inf)
    best = np.max(hi)
    if not np.isfinite(best) or best <= hi[0] * (1.0 + 1e-9):
        return 0.0
    return float(PHI_SCAN[int(np.argmax(hi >= best * (1.0 - 1e-9)))])


def coarse_candidates(task: Task, thetas, caps) -> list[tuple[int, float, float, float]]:
    """(slot, theta, alpha, tilt) for the first search: fractions of alpha_rm and of phi_cap."""
    lim = task.limits
    out = []
    for slot, (theta, cap) in enumerate(zip(thetas, caps)):
        if cap <= 0.0:
            continue
        for fa in ALPHA_FRACTIONS:
            for ft in TILT_FRACTIONS:
                out.append((slot, theta, fa * lim.angular_acceleration, ft * cap))
    return out


def refined_candidates(task: Task, slot: int, theta: float, cap: float, best: TiltPhase) -> list[tuple[int, float, float, float]]:
    """Neighbours of the best first-search candidate: alpha and tilt scaled by 0.8..1.25 and
    0.7..1.4 (alpha capped at alpha_rm, tilt at phi_cap)."""
    lim = task.limits
    out = []
    for fa in REFINE_ALPHA:
        for ft in REFINE_TILT:
            if fa == 1.0 and ft == 1.0:
                continue
            out.append((slot, theta, min(fa * best.alpha, lim.angular_acceleration), min(ft * best.tilt, cap)))
    return out


def tilt_phases(task: Task, candidates, n_slots: int, tilt_term_sign: float = -1.0) -> list[list[TiltPhase]]:
    """Build the tilting acceleration phases of ``candidates`` = [(slot, theta, alpha, tilt)]
    in one batch; returns the feasible ones grouped by slot (one slot per line elevation).
    ``tilt_term_sign``: see :func:`toptray.planar.acceleration_bounds`."""
    lim = task.limits
    out: list[list[TiltPhase]] = [[] for _ in range(n_slots)]
    if not candidates:
        return out
    cand_slot = np.array([c[0] for c in candidates], dtype=int)
    cand_theta, cand_alpha, cand_tilt = (np.array([c[k] for c in candidates], dtype=float) for k in (1, 2, 3))
    C = len(candidates)
    durations, jerks = symmetric_rest_to_rest_batch(cand_tilt, lim.angular_velocity, cand_alpha, lim.angular_jerk)
    durations[durations < 1e-9] = 0.0  # rounding leftovers of empty phases
    owner, t, phi, phid, phidd = _segment_samples(durations, jerks, 1.0)
    # prepend the t = 0 node (rest) of every candidate
    first = np.searchsorted(owner, np.arange(C))
    owner = np.insert(owner, first, np.arange(C))
    t, phi, phid, phidd = (np.insert(x, first, 0.0) for x in (t, phi, phid, phidd))
    starts = np.searchsorted(owner, np.arange(C))
    # the limit at the nodes and at the midpoints of the grid intervals (one per interval)
    mid_owner, _, *mid_state = _segment_samples(durations, jerks, 0.5)
    n_nodes = t.size
    a_lo, a_hi = acceleration_bounds(
        task,
        np.concatenate([cand_theta[owner], cand_theta[mid_owner]]),
        *(np.concatenate([x, m]) for x, m in zip((phi, phid, phidd), mid_state)),
        tilt_term_sign=tilt_term_sign,
    )
    a_hi_mid = a_hi[n_nodes:]
    a_lo, a_hi = a_lo[:n_nodes], a_hi[:n_nodes]
    is_first = np.zeros(n_nodes, bool)
    is_first[starts] = True
    left = np.flatnonzero(~is_first) - 1  # left node of every interval
    # lower the two nodes of an interval where the straight line between them would pass above
    # the limit (a convex stretch of a_hi), by twice the excess at the midpoint: that bounds the
    # excess of a quadratic on the interval, with room for the cubic term
    excess = np.maximum(0.0, 0.5 * (a_hi[left] + a_hi[left + 1]) - a_hi_mid)
    upper = a_hi.copy()
    np.subtract.at(upper, left, 2.0 * excess)
    np.subtract.at(upper, left + 1, 2.0 * excess)
    upper[starts] = 0.0  # the motion starts from rest with zero acceleration
    a = _lower_envelope_batch(t, upper, starts, lim.jerk)
    bad = (~is_first & (a_hi < 0.0)) | (a_lo > a_hi) | (a < a_lo)
    bad_cand = np.bincount(owner[bad], minlength=C) > 0
    ends = np.append(starts[1:], n_nodes) - 1
    # trapezoid rule (exact for the piecewise-linear acceleration), per candidate
    area = np.zeros(n_nodes)
    area[1:] = 0.5 * (a[1:] + a[:-1]) * np.diff(t)
    area[starts] = 0.0
    half_v = np.bincount(owner, weights=area, minlength=C)
    for c in range(C):
        if bad_cand[c] or a[ends[c]] <= 0.0:
            continue
        sl = slice(starts[c], ends[c] + 1)
        out[cand_slot[c]].append(
            TiltPhase(
                float(cand_alpha[c]),
                float(cand_tilt[c]),
                durations[c],
                jerks[c],
                t[sl],
                a[sl],
                2.0 * half_v[c],
                2.0 * float(t[ends[c]]),
                float(a[ends[c]]),
            )
        )
    return out


def _scurve_phase_time(v, a_lim, j):
    v = np.asarray(v, dtype=float)
    trap = v >= a_lim * a_lim / j
    with np.errstate(invalid="ignore"):
        return np.where(trap, v / a_lim + a_lim / j, 2.0 * np.sqrt(np.maximum(v, 0.0) / j))


def _phase_table(v, cands: list[TiltPhase], a_level: float, j: float):
    """(time, index) of the fastest phase to each velocity in v; index -1 is the S-curve."""
    times = _scurve_phase_time(v, a_level, j)[None, :]
    if cands:
        vg = np.array([c.v_gain for c in cands])[:, None]
        dur = np.array([c.duration for c in cands])[:, None]
        ah = np.array([c.a_hold for c in cands])[:, None]
        tilt_times = np.where(v >= vg, dur + (v - vg) / ah, np.inf)
        times = np.vstack([times, tilt_times])
    idx = np.argmin(times, axis=0)
    return times[idx, np.arange(v.size)], idx - 1


def _phase_time_single(v, k, cands, a_level, j):
    if k < 0:
        return float(_scurve_phase_time(v, a_level, j))
    return float(cands[k].time_to(v))


def _choose(task: Task, acc, dec, a_acc, a_dec):
    """Peak velocity and candidates minimising p/v + (T_acc + T_dec)/2 with the distance fitting."""
    lim = task.limits
    p, vmax, j = task.distance, lim.velocity, lim.jerk
    v = vmax * V_FRACTIONS
    ta, ia = _phase_table(v, acc, a_acc, j)
    td, id_ = _phase_table(v, dec, a_dec, j)
    dist = 0.5 * v * (ta + td)
    total = np.where(dist <= p, p / v + 0.5 * (ta + td), np.inf)
    best = []
    # the pure S-curve (the scurve planner's plan) is always a contender
    prof = rest_to_rest(p, vmax, a_acc, a_dec, j)
    best.append((prof.duration, prof.peak_velocity, -1, -1))
    if np.any(np.isfinite(total)):
        g = int(np.argmin(total))
        ka, kd = int(ia[g]), int(id_[g])
        best.append((float(total[g]), float(v[g]), ka, kd))
        # refine: the largest velocity for this pair with the distance still fitting
        def fits(vv):
            t1 = _phase_time_single(vv, ka, acc, a_acc, j)
            t2 = _phase_time_single(vv, kd, dec, a_dec, j)
            return 0.5 * vv * (t1 + t2) <= p, t1, t2

        lo, hi = float(v[g]), vmax
        ok, t1, t2 = fits(hi)
        if ok:
            lo = hi
        else:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if fits(mid)[0]:
                    lo = mid
                else:
                    hi = mid
        ok, t1, t2 = fits(lo)
        if ok:
            best.append((p / lo + 0.5 * (t1 + t2), lo, ka, kd))
    return min(best, key=lambda b: b[0])


def _phase_segments(v: float, k: int, cands: list[TiltPhase], a_level: float, j: float):
    """(translation durations, jerks, lean durations, lean jerks) of a phase from rest to v."""
    if k < 0:
        d, jj = accel_phase_segments(v, a_level, j)
        return d, jj, np.array([d.sum()]), np.zeros(1)
    c = cands[k]
    hold = (v - c.v_gain) / c.a_hold
    dt = np.diff(c.grid)
    jt = np.diff(c.accel) / dt
    tr_d = np.concatenate([dt, [hold], dt[::-1]])
    tr_j = np.concatenate([jt, [0.0], -jt[::-1]])
    ln_d = np.concatenate([c.lean_durations, [hold], c.lean_durations[::-1]])
    ln_j = np.concatenate([c.lean_jerks, [0.0], -c.lean_jerks[::-1]])
    return tr_d, tr_j, ln_d, ln_j


def plan_paper(task: Task, *, eq2_as_printed: bool = False):
    """The paper's planner (see the module docstring). ``eq2_as_printed``: Eq. 2 with alpha read
    as the lean's own acceleration (+phi'', the sense of the paper's Table 1), which overstates
    the admissible acceleration by 2 I_R |phi''| / m: the benchmarks' ``paper-as-printed``
    variant, to show which of the paper's figures it reproduces; its plans fail the check."""
    lim = task.limits
    sign = 1.0 if eq2_as_printed else -1.0
    uh = task.horizontal_direction
    if uh is None:
        traj, info = plan_scurve(task)
        info["note"] = "vertical line: no lean helps (no tangential force); level-tray S-curve"
        return traj, info
    theta = task.elevation
    a_acc, a_dec = level_tray_limits(task)
    thetas = [theta, -theta]
    caps = [tilt_cap(task, th) for th in thetas]
    acc, dec = tilt_phases(task, coarse_candidates(task, thetas, caps), 2, sign)
    total, v, ka, kd = _choose(task, acc, dec, a_acc, a_dec)
    # second search around the chosen candidates
    more = []
    if ka >= 0:
        more += refined_candidates(task, 0, theta, caps[0], acc[ka])
    if kd >= 0:
        more += refined_candidates(task, 1, -theta, caps[1], dec[kd])
    if more:
        acc2, dec2 = tilt_phases(task, more, 2, sign)
        acc, dec = acc + acc2, dec + dec2
        total, v, ka, kd = _choose(task, acc, dec, a_acc, a_dec)

    d1, j1, l1, lj1 = _phase_segments(v, ka, acc, a_acc, lim.jerk)
    d2, j2, l2, lj2 = _phase_segments(v, kd, dec, a_dec, lim.jerk)
    t_acc, t_dec = d1.sum(), d2.sum()
    cruise = max(0.0, (task.distance - 0.5 * v * (t_acc + t_dec)) / v)
    # deceleration = acceleration phase of the reversed line, run backwards in time:
    # translation jerk j_D(t) = j_A(T - t); lean phi_D(t) = -phi_A(T - t) -> jerk j_A(T - t)
    progress = JerkSegments.from_jerks(
        np.concatenate([d1, [cruise], d2[::-1]]), np.concatenate([j1, [0.0], j2[::-1]])
    )
    lean = JerkSegments.from_jerks(
        np.concatenate([l1, [cruise], l2[::-1]]), np.concatenate([lj1, [0.0], lj2[::-1]])
    )
    traj = trajectory_for(task, progress, lean)

    body = task.body
    alpha_tip = GRAVITY * body.support_radius(task.margin) * body.mass / body.inertia_base

    def describe(k, cands, name):
        if k < 0:
            return {f"{name}_tilt_deg": 0.0, f"{name}_alpha": 0.0}
        c = cands[k]
        return {f"{name}_tilt_deg": math.degrees(c.tilt), f"{name}_alpha": c.alpha}

    info = {
        "peak_velocity": v,
        "phase_times": (float(t_acc), float(cruise), float(t_dec)),
        "accel_limit_level": a_acc,
        "decel_limit_level": a_dec,
    }
    info.update(describe(ka, acc, "accel"))
    info.update(describe(kd, dec, "decel"))
    info["pure_rotation_tipping_alpha"] = alpha_tip
    info["eq2_as_printed"] = eq2_as_printed
    notes = ["Eq. 2 as printed (alpha = +phi''): not physically feasible in general"] if eq2_as_printed else []
    if lim.angular_acceleration > alpha_tip and not eq2_as_printed:
        used = [info["accel_alpha"], info["decel_alpha"]]
        used = [u for u in used if u > 0]
        notes.append(
            f"alpha_rm = {lim.angular_acceleration:.3g} rad/s^2 alone would tip the object "
            f"(g r m / I_R = {alpha_tip:.3g} rad/s^2); used "
            + (", ".join(f"{u:.3g}" for u in used) + " rad/s^2" if used else "no rotation")
        )
    if ka < 0 and kd < 0:
        notes.append("no tilting candidate beat the level-tray S-curve")
    info["note"] = "; ".join(notes)
    info["phase_candidates"] = len(acc) + len(dec)
    return traj, info
