r"""Independent check of a planned trajectory on its 1 kHz samples.

This module shares no code with the planners or with :mod:`toptray.physics`: it recomputes the
contact wrench in the world frame with full inertia tensors,

.. math::

    r = h/2\,n, \quad a_O = a + \alpha\times r + \omega\times(\omega\times r), \quad
    F = m(a_O - g), \quad I_W = R\,I_O\,R^T, \quad
    M_R = I_W\alpha + \omega\times(I_W\omega) + r\times F,

splits it into the normal force F_n = F.n, the tangential force F - F_n n, the centre of
pressure s = n x M_t / F_n (M_t the tray-plane part of M_R) and the torsion M_R.n, and checks

* physics: F_n > 0; |s| <= (1-F) r; |F_t| <= (1-F) mu F_n; |tau_n| <= 2/3 (1-F) mu r F_n;
* limits: |v|, |a|, |jerk|, |omega|, |alpha|, |d alpha/dt| against the task's limits;
* the task: starts at ``start`` and ends at ``start + delta`` at rest with the tray level, and
  never leaves the line. The line, not the segment: how far the motion goes behind the start
  and past the end along it is measured (``max_behind_start``, ``max_past_end`` [m]), not
  judged.

:func:`samples_from_csv` rebuilds every derivative from an exported CSV's positions and
quaternions alone by finite differences, so a file can be judged without its planner.

Tolerances. ``contact_tol`` = 1e-3 (relative, on the ratios |s|/rho, |F_t|/(mu' F_n)) is the
acceptance tolerance of the 1 kHz check: collocated plans are exact at nodes only and finite
differences of a CSV carry O(dt^2) errors. ``limit_tol`` = 1e-6 relative on the analytic
samples (the planners hit limits exactly; this admits rounding only).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidInput
from .model import GRAVITY, Task
from .trajectory import Samples

CONTACT_TOL = 1e-3
LIMIT_TOL = 1e-6
#: Finite differences of a CSV: one-sided differences at the ends and the 1 ms stencil
#: smear each jerk switch; 5 % on the kinematic limits covers that (measured <= 1 %).
CSV_LIMIT_TOL = 5e-2
POSITION_TOL = 1e-9  # m, end points and distance from the line (rounding of the CSV: 1e-15 rel)
REST_TOL = 1e-6  # m/s, m/s^2, rad and rad/s at the two ends


@dataclass
class CheckReport:
    """Outcome of :func:`check_samples`: ``passed`` and the worst value of every quantity."""

    passed: bool
    metrics: dict = field(default_factory=dict)
    violations: list = field(default_factory=list)

    def summary(self, shown: int = 3) -> str:
        """"passed", or "failed: " and the first ``shown`` violations (the count of the others
        after them; :attr:`violations` has them all): a line for a message, also when a wild
        iterate breaks every bound."""
        if self.passed:
            return "passed"
        more = len(self.violations) - shown
        return "failed: " + "; ".join(self.violations[:shown]) + (f"; and {more} more" if more > 0 else "")


def contact_quantities(smp: Samples, task: Task) -> dict:
    """Normal force [N], CoP [m], tangential force [N], torsion [N m] on every sample."""
    body = task.body
    m = body.mass
    R = smp.rotation
    n = R[:, :, 2]
    r_vec = body.com_height * n
    om, al, a = smp.omega, smp.alpha, smp.acceleration
    a_O = a + np.cross(al, r_vec) + np.cross(om, np.cross(om, r_vec))
    F = m * (a_O - np.array([0.0, 0.0, -GRAVITY]))
    I_W = R @ body.inertia_com @ np.transpose(R, (0, 2, 1))
    Iw = np.einsum("nij,nj->ni", I_W, om)
    Ia = np.einsum("nij,nj->ni", I_W, al)
    M = Ia + np.cross(om, Iw) + np.cross(r_vec, F)
    Fn = np.einsum("ni,ni->n", F, n)
    Ft = F - Fn[:, None] * n
    tau = np.einsum("ni,ni->n", M, n)
    Mt = M - tau[:, None] * n
    with np.errstate(divide="ignore", invalid="ignore"):
        cop = np.cross(n, Mt) / Fn[:, None]
    return {"normal_force": Fn, "cop": cop, "tangential_force": Ft, "torsion": tau}


def _worst(values: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    if values.size == 0:
        return 0.0, 0.0
    if np.any(~np.isfinite(values)):
        i = int(np.argmax(~np.isfinite(values)))
        return float("nan"), float(t[i])
    i = int(np.argmax(values))
    return float(values[i]), float(t[i])


def check_samples(
    smp: Samples,
    task: Task,
    *,
    limit_tol: float = LIMIT_TOL,
    contact_tol: float = CONTACT_TOL,
    rest_tol: float = REST_TOL,
    position_tol: float = POSITION_TOL,
) -> CheckReport:
    """Judge the samples of a trajectory for ``task`` (see the module docstring).

    ``position_tol`` [m per m of distance, at least 1 m]: the allowed distance from the line and
    from the end points (robot plans, which hold R on the line at the collocation points only,
    pass a looser one)."""
    body, lim, F = task.body, task.limits, task.margin
    t = smp.t
    viol: list[str] = []
    metrics: dict = {}

    arrays = [smp.position, smp.velocity, smp.acceleration, smp.jerk, smp.rotation, smp.omega, smp.alpha, smp.angular_jerk]
    if not all(np.all(np.isfinite(x)) for x in arrays):
        return CheckReport(False, {}, ["non-finite values in the samples"])

    cq = contact_quantities(smp, task)
    Fn = cq["normal_force"]
    with np.errstate(divide="ignore", invalid="ignore"):
        cop_ratio = np.where(Fn > 0, np.linalg.norm(cq["cop"], axis=1) / body.radius, np.inf)
        fric_ratio = np.where(Fn > 0, np.linalg.norm(cq["tangential_force"], axis=1) / (body.friction * Fn), np.inf)
        tors_ratio = np.where(Fn > 0, np.abs(cq["torsion"]) / (2.0 / 3.0 * body.friction * body.radius * Fn), np.inf)
    tilt = np.degrees(np.arccos(np.clip(smp.rotation[:, 2, 2], -1.0, 1.0)))

    metrics["max_cop_ratio"], t_cop = _worst(cop_ratio, t)
    metrics["min_normal_force"] = float(np.min(Fn))
    metrics["max_friction_ratio"], t_fr = _worst(fric_ratio, t)
    metrics["max_torsion_ratio"], t_to = _worst(tors_ratio, t)
    metrics["max_tilt_deg"] = float(np.max(tilt))

    if metrics["min_normal_force"] <= 0.0:
        i = int(np.argmin(Fn))
        viol.append(f"lift-off: normal force {Fn[i]:.4g} N at t = {t[i]:.4f} s")
    allowed = 1.0 - F
    for name, val, tt in (
        ("centre of pressure |s|/r", metrics["max_cop_ratio"], t_cop),
        ("friction |F_t|/(mu F_n)", metrics["max_friction_ratio"], t_fr),
        ("torsion |tau|/(2/3 mu r F_n)", metrics["max_torsion_ratio"], t_to),
    ):
        if not val <= allowed * (1.0 + contact_tol):
            viol.append(f"{name} = {val:.6g} > {allowed:.6g} at t = {tt:.4f} s")

    for name, vec, limit in (
        ("speed", smp.velocity, lim.velocity),
        ("acceleration", smp.acceleration, lim.acceleration),
        ("jerk", smp.jerk, lim.jerk),
        ("angular velocity", smp.omega, lim.angular_velocity),
        ("angular acceleration", smp.alpha, lim.angular_acceleration),
        ("angular jerk", smp.angular_jerk, lim.angular_jerk),
    ):
        mag = np.linalg.norm(vec, axis=1)
        worst, tt = _worst(mag, t)
        metrics["max_" + name.replace(" ", "_")] = worst
        if worst > limit * (1.0 + limit_tol):
            viol.append(f"{name} {worst:.6g} exceeds its limit {limit:.6g} by {worst / limit - 1:.2g} relative "
                        f"at t = {tt:.4f} s")

    # the task itself
    u = task.direction
    rel = smp.position - task.start
    off_line = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)
    metrics["line_deviation"] = float(np.max(off_line))
    # how far the motion leaves the segment along the line [m] (not a violation: the task is
    # the line; a time-optimal plan may back up a little to build up its lean, see the README)
    progress = rel @ u
    metrics["max_behind_start"] = float(max(0.0, -np.min(progress)))
    metrics["max_past_end"] = float(max(0.0, np.max(progress) - task.distance))
    metrics["start_error"] = float(np.linalg.norm(smp.position[0] - task.start))
    metrics["end_error"] = float(np.linalg.norm(smp.position[-1] - (task.start + task.delta)))
    scale = max(1.0, task.distance)
    if metrics["line_deviation"] > position_tol * scale:
        viol.append(f"leaves the line by {metrics['line_deviation']:.3g} m")
    if metrics["start_error"] > position_tol * scale:
        viol.append(f"starts {metrics['start_error']:.3g} m away from the start point")
    if metrics["end_error"] > position_tol * scale:
        viol.append(f"ends {metrics['end_error']:.3g} m away from the target")
    for idx, where in ((0, "start"), (-1, "end")):
        rest = max(
            np.linalg.norm(smp.velocity[idx]),
            np.linalg.norm(smp.acceleration[idx]),
            np.linalg.norm(smp.omega[idx]),
            np.radians(tilt[idx]),
        )
        if rest > rest_tol:
            viol.append(f"not at rest with a level tray at the {where} ({rest:.3g})")
    return CheckReport(not viol, metrics, viol)


def excess_ratios(metrics: dict, task: Task) -> tuple[float, dict]:
    """(contact ratio, {limit name: ratio}) of a check's worst values to the task's bounds:
    max(|s|/r, |F_t|/(mu F_n)) / (1 - F), and |v|, |a|, |jerk|, |omega|, |alpha|, |d alpha/dt|
    over their :class:`~toptray.model.Limits` (keys as the Limits fields). Above 1: exceeded."""
    lim = task.limits
    contact = max(metrics["max_cop_ratio"], metrics["max_friction_ratio"]) / (1.0 - task.margin)
    limits = {
        "velocity": metrics["max_speed"] / lim.velocity,
        "acceleration": metrics["max_acceleration"] / lim.acceleration,
        "jerk": metrics["max_jerk"] / lim.jerk,
        "angular_velocity": metrics["max_angular_velocity"] / lim.angular_velocity,
        "angular_acceleration": metrics["max_angular_acceleration"] / lim.angular_acceleration,
        "angular_jerk": metrics["max_angular_jerk"] / lim.angular_jerk,
    }
    return contact, limits


#: A bound counts as binding when the 1 kHz worst value reaches this fraction of it: the
#: optimum holds an active bound exactly at its nodes, so the samples reach it to rounding.
BINDING_FRACTION = 0.999
#: The same for the joint check, whose velocities and accelerations are finite differences
#: with errors up to 0.5 % of a limit next to a jerk switch (see toptray.robot.check).
JOINT_BINDING_FRACTION = 0.99


def binding_constraints(metrics: dict, task: Task) -> list[str]:
    """Names of the constraints a plan holds at their bound, from its check metrics: "tipping"
    (|s| = (1-F) r), "sliding", the Cartesian limits (Limits field names) and, for robot plans,
    "joint <quantity> (q<i>,...)" and "joint position"."""
    contact, limits = excess_ratios(metrics, task)
    rho = 1.0 - task.margin
    names = []
    if metrics["max_cop_ratio"] / rho >= BINDING_FRACTION:
        names.append("tipping")
    if metrics["max_friction_ratio"] / rho >= BINDING_FRACTION:
        names.append("sliding")
    names += [k for k, r in limits.items() if r >= BINDING_FRACTION]
    for k in ("velocity", "acceleration", "jerk", "torque", "torque_rate"):
        ratios = metrics.get(f"max_joint_{k}_ratio")
        if ratios is not None:
            joints = [str(j + 1) for j, x in enumerate(ratios) if x >= JOINT_BINDING_FRACTION]
            if joints:
                names.append(f"joint {k.replace('_', ' ')} (q{',q'.join(joints)})")
    if metrics.get("min_joint_limit_distance", np.inf) < 1e-3:  # rad: within 1 mrad of a stop
        names.append("joint position")
    return names


def not_a_trajectory(path, why) -> InvalidInput:
    """The error of a file that is not a toptray trajectory CSV, saying why."""
    return InvalidInput(f"FILE.csv {str(path)!r} is not a toptray trajectory CSV ({why})")


def read_csv(path) -> dict:
    """Columns of an exported trajectory CSV as float arrays keyed by header name.
    :class:`~toptray.errors.InvalidInput` if the file does not exist or is not such a CSV."""
    if not isinstance(path, (str, os.PathLike)) or not os.path.isfile(path):
        raise InvalidInput(f"FILE.csv {str(path) if isinstance(path, os.PathLike) else path!r} does not exist")
    import warnings

    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty file is reported below, not warned about
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (ValueError, StopIteration, UnicodeDecodeError) as exc:
        raise not_a_trajectory(path, str(exc) or "empty file") from None
    if data.shape[0] < 2 or data.shape[1] != len(header):
        raise not_a_trajectory(path, f"{data.shape[0]} data rows of {data.shape[1]} columns under a header of {len(header)}")
    return {name: data[:, i] for i, name in enumerate(header)}


def columns(cols: dict, names, path) -> list:
    """The named columns of :func:`read_csv`'s ``cols``; a missing one is named in the error."""
    missing = [n for n in names if n not in cols]
    if missing:
        raise not_a_trajectory(path, f"no column {', '.join(missing)}")
    return [cols[n] for n in names]


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def samples_from_csv(path) -> Samples:
    """Samples rebuilt from a CSV's t, x, y, z, qw..qz columns only (finite differences).

    Derivatives use second-order central differences on the (possibly non-uniform) time grid;
    the world angular velocity is omega = 2 (dq/dt) q^* (vector part). The motion is
    rest-to-rest, so the tray holds still before t = 0 and after the last row: the samples are
    padded with that rest state, which keeps every difference central (one-sided differences
    at the ends would report accelerations of order j dt that the motion does not have).
    A last interval shorter than 1 % of the period is merged into the one before it.
    """
    t, x, y, z, qw, qx, qy, qz = columns(read_csv(path), ("t", "x", "y", "z", "qw", "qx", "qy", "qz"), path)
    p = np.column_stack([x, y, z])
    q = np.column_stack([qw, qx, qy, qz])
    if t.size >= 3 and (t[-1] - t[-2]) < 0.01 * (t[1] - t[0]):
        t, p, q = np.delete(t, -2), np.delete(p, -2, axis=0), np.delete(q, -2, axis=0)
    n_pad = 4
    dt = t[1] - t[0] if t.size > 1 else 1e-3
    t = np.concatenate([t[0] - dt * np.arange(n_pad, 0, -1), t, t[-1] + dt * np.arange(1, n_pad + 1)])
    p = np.concatenate([np.repeat(p[:1], n_pad, 0), p, np.repeat(p[-1:], n_pad, 0)])
    q = np.concatenate([np.repeat(q[:1], n_pad, 0), q, np.repeat(q[-1:], n_pad, 0)])
    # same hemisphere for consecutive quaternions
    sign = np.sign(np.sum(q[1:] * q[:-1], axis=1))
    sign[sign == 0] = 1.0
    q[1:] *= np.cumprod(sign)[:, None]

    def d(x):
        return np.gradient(x, t, axis=0)

    v = d(p)
    a = d(v)
    j = d(a)
    qd = d(q)
    w, x, y, z = q.T
    qconj = np.column_stack([w, -x, -y, -z])
    # vector part of 2 qd * conj(q)
    pw, px, py, pz = qd.T
    cw, cx, cy, cz = qconj.T
    omega = 2.0 * np.column_stack(
        [
            pw * cx + px * cw + py * cz - pz * cy,
            pw * cy - px * cz + py * cw + pz * cx,
            pw * cz + px * cy - py * cx + pz * cw,
        ]
    )
    alpha = d(omega)
    ang_jerk = d(alpha)
    keep = slice(n_pad, -n_pad)
    return Samples(
        t[keep], p[keep], v[keep], a[keep], j[keep], q[keep], _quat_to_matrix(q[keep]), omega[keep], alpha[keep], ang_jerk[keep]
    )


def check_csv(path, task: Task, *, limit_tol: float = CSV_LIMIT_TOL, contact_tol: float = CONTACT_TOL,
              position_tol: float = POSITION_TOL) -> CheckReport:
    """:func:`check_samples` on the finite-difference samples of an exported CSV.

    At the two ends the differences of a rest-to-rest motion sampled at dt are of order
    j_max dt (acceleration) and j_max dt^2 (velocity), so "at rest" is judged to
    2 max(j_max, j_r) dt there."""
    smp = samples_from_csv(path)
    dt = smp.t[1] - smp.t[0] if smp.t.size > 1 else 1e-3
    lim = task.limits
    rest_tol = 2.0 * max(lim.jerk, lim.angular_jerk) * dt
    return check_samples(smp, task, limit_tol=limit_tol, contact_tol=contact_tol, rest_tol=rest_tol, position_tol=position_tol)
