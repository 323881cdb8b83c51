r"""A joint-space plan of the Panda and its 1 kHz samples.

The joint positions are piecewise cubics: q_j(t) = :class:`~toptray.piecewise.JerkSegments` of
the constant joint jerks on the mesh intervals, from q(0) = q_0 at rest. The Cartesian columns
of the export are the *forward kinematics of q* by numeric Pinocchio (not the OCP's CasADi
transcription): position and rotation of the tray frame, its world-aligned velocity, angular
velocity, classical acceleration and angular acceleration; the linear and angular jerks are
central differences of those accelerations over +-1e-6 s of the exact polynomial q(t)
(truncation O(1e-12 d^3a/dt^3), far below the limits' scale). The joint torques are numeric
``pinocchio.rnea`` of (q, q', q'') with the payload, and their rates (``dtau``, for the planner's
own checks) central differences of it over the same +-1e-6 s (rounding about 1e-16 |tau| / 1e-6
s, 1e-8 N m/s; :func:`torque_rates` gives them exactly, 3.5 times slower).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..piecewise import JerkSegments
from ..trajectory import CSV_COLUMNS, Samples, atomic_write, sample_times, samples_table

JOINT_COLUMNS = [f"q{i}" for i in range(1, 8)] + [f"tau{i}" for i in range(1, 8)]
ROBOT_CSV_COLUMNS = CSV_COLUMNS + JOINT_COLUMNS
#: half-step of the central differences of the accelerations for the jerk columns [s]
JERK_STEP = 1e-6


@dataclass
class RobotSamples(Samples):
    """:class:`~toptray.trajectory.Samples` plus joint positions q (N, 7) [rad], their three
    derivatives and the joint torques tau (N, 7) [N m]."""

    q: np.ndarray = None
    dq: np.ndarray = None
    ddq: np.ndarray = None
    dddq: np.ndarray = None
    tau: np.ndarray = None
    #: the torque rates [N m / s]: central differences of numeric ``pinocchio.rnea`` over
    #: +-JERK_STEP of the exact polynomial q(t), as the jerk columns (:meth:`JointTrajectory.sample`)
    dtau: np.ndarray = None


def _quaternion(R: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    q = pin.Quaternion(R)
    return np.array([q.w, q.x, q.y, q.z])


@dataclass
class JointTrajectory:
    """Joint jerks ``jerk`` (K, 7) [rad/s^3] over intervals ``durations`` (K,) [s] from the rest
    configuration ``q0``, for ``robot`` (:class:`~toptray.robot.panda.PandaTray`)."""

    robot: object
    q0: np.ndarray
    durations: np.ndarray
    jerk: np.ndarray

    def __post_init__(self):
        self.joints = [JerkSegments.from_jerks(self.durations, self.jerk[:, j], x0=float(self.q0[j])) for j in range(len(self.q0))]

    @property
    def duration(self) -> float:
        return self.joints[0].duration

    def stretched(self, s: float) -> "JointTrajectory":
        """The same path at the time t -> s t: q_s(t) = q(t / s), every interval s times as long
        and the jerks divided by s^3 (so the velocities by s, the accelerations by s^2)."""
        return JointTrajectory(self.robot, self.q0, self.durations * s, self.jerk / s**3)

    def joint_state(self, t, order: int) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.column_stack([s.evaluate(t, order) for s in self.joints])

    def _accelerations(self, q, dq, ddq):
        """The tray frame's world-aligned classical acceleration and angular acceleration (n, 3)
        and the joint torques (n, 7) at joint states (q, dq, ddq) (n, 7)."""
        import pinocchio as pin

        model, fid = self.robot.model, self.robot.tray_frame
        data = model.createData()
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        n = q.shape[0]
        a, al, tau = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, model.nv))
        for i in range(n):
            pin.forwardKinematics(model, data, q[i], dq[i], ddq[i])
            A = pin.getFrameClassicalAcceleration(model, data, fid, ref)
            a[i], al[i] = A.linear, A.angular
            tau[i] = pin.rnea(model, data, q[i], dq[i], ddq[i])
        return a, al, tau

    def _cartesian(self, q, dq, ddq):
        import pinocchio as pin

        model, fid = self.robot.model, self.robot.tray_frame
        data = model.createData()
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        n = q.shape[0]
        out = {k: np.empty((n, 3)) for k in ("p", "v", "w", "a", "al")}
        out["R"] = np.empty((n, 3, 3))
        for i in range(n):
            pin.forwardKinematics(model, data, q[i], dq[i], ddq[i])
            pin.updateFramePlacement(model, data, fid)
            M = data.oMf[fid]
            V = pin.getFrameVelocity(model, data, fid, ref)
            A = pin.getFrameClassicalAcceleration(model, data, fid, ref)
            out["p"][i], out["R"][i] = M.translation, M.rotation
            out["v"][i], out["w"][i] = V.linear, V.angular
            out["a"][i], out["al"][i] = A.linear, A.angular
        return out

    def sample(self, t) -> RobotSamples:
        import pinocchio as pin

        t = np.atleast_1d(np.asarray(t, dtype=float))
        q, dq, ddq, dddq = (self.joint_state(t, k) for k in range(4))
        c = self._cartesian(q, dq, ddq)
        t_ahead, t_behind = (np.clip(t + sign * JERK_STEP, 0.0, self.duration) for sign in (1.0, -1.0))
        ahead, behind = (self._accelerations(*(self.joint_state(ts, k) for k in range(3))) for ts in (t_ahead, t_behind))
        dt = (t_ahead - t_behind)[:, None]
        jerk, ang_jerk, dtau = ((x1 - x0) / dt for x1, x0 in zip(ahead, behind))
        model, data = self.robot.model, self.robot.model.createData()
        tau = np.array([pin.rnea(model, data, q[i], dq[i], ddq[i]) for i in range(t.size)])
        quat = np.array([_quaternion(R) for R in c["R"]])
        # one sign convention for the quaternions (w >= 0 at the start, then continuous)
        for i in range(1, quat.shape[0]):
            if quat[i] @ quat[i - 1] < 0:
                quat[i] = -quat[i]
        return RobotSamples(t, c["p"], c["v"], c["a"], jerk, quat, c["R"], c["w"], c["al"], ang_jerk,
                            q=q, dq=dq, ddq=ddq, dddq=dddq, tau=tau, dtau=dtau)

    def sample_1khz(self) -> RobotSamples:
        """The samples at 1 kHz, computed once per trajectory (the planner's last check and the
        final check sample the same plan; the joints are fixed at construction)."""
        if getattr(self, "_samples_1khz", None) is None:
            self._samples_1khz = self.sample(sample_times(self.duration))
        return self._samples_1khz

    def to_csv(self, path: str | os.PathLike, samples: RobotSamples | None = None) -> None:
        write_robot_csv(path, samples if samples is not None else self.sample_1khz())


def torque_rates(robot, smp: RobotSamples) -> np.ndarray:
    r"""The exact torque rates [N m / s] at the samples of a joint trajectory,

    .. math:: \dot\tau = \frac{\partial \tau}{\partial q} \dot q + \frac{\partial \tau}{\partial \dot q} \ddot q
        + M(q)\, \dddot q,

    from pinocchio's RNEA derivatives (``computeRNEADerivatives``; its M is the upper triangle)
    with the joint states of ``smp`` (the planner's own samples: the independent check instead
    differences numeric torques)."""
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    out = np.empty_like(smp.q)
    lower = np.tril_indices(model.nv, -1)
    for i in range(smp.t.size):
        pin.computeRNEADerivatives(model, data, smp.q[i], smp.dq[i], smp.ddq[i])
        M = data.M.copy()
        M[lower] = M.T[lower]  # the upper triangle mirrored
        out[i] = data.dtau_dq @ smp.dq[i] + data.dtau_dv @ smp.ddq[i] + M @ smp.dddq[i]
    return out


def write_robot_csv(path, smp: RobotSamples) -> None:
    """The foundation CSV columns followed by q1..q7 and tau1..tau7, written atomically."""
    table = np.column_stack([samples_table(smp), smp.q, smp.tau])
    fmt = ["%.17g"] + ["%.15g"] * (table.shape[1] - 1)

    def write(f):
        f.write(",".join(ROBOT_CSV_COLUMNS) + "\n")
        np.savetxt(f, table, fmt=fmt, delimiter=",")

    atomic_write(path, write)
