r"""Kinematics and inverse dynamics of a ``pinocchio.Model`` on CasADi symbols.

PyPI's ``pin`` wheels have no ``pinocchio.casadi``; this module transcribes what the OCP needs
over the numeric model's data (joint placements, axes, inertias, frames). When
``pinocchio.casadi`` can be imported (conda-forge builds), :func:`robot_functions` builds the
same functions with it instead, and the tests compare both paths with numeric Pinocchio.

Conventions are Pinocchio's: spatial motion m = (v, w) (linear first), expressed in the joint
frame; i_M_j = (R, p) maps frame j to frame i. With the parent lambda(i), the joint placement
lambda_M_i = M_i^0 X_J(q_i) and the motion subspace S_i:

.. math::

    v_i = {}^i X_{\lambda} v_\lambda + S_i \dot q_i, \qquad
    a_i = {}^i X_{\lambda} a_\lambda + S_i \ddot q_i + v_i \times S_i \dot q_i, \qquad
    f_i = I_i a_i + v_i \times^* I_i v_i,

    \tau_i = S_i^T f_i, \qquad f_\lambda \mathrel{+}= {}^\lambda X_i^* f_i
    \quad (\text{RNEA, with } a_0 = -g).

Frame kinematics (world-aligned, at the frame origin o with offset r in its joint frame):
position and rotation from the placements; velocity v_o = R_i (v_i + w_i x r), omega = R_i w_i;
classical acceleration a_o = R_i (a_i + alpha_i x r + w_i x (v_i + w_i x r)), alpha = R_i alpha_i
(the kinematic pass, without gravity).

Supported joints: revolute about x, y, z or an unaligned axis, and prismatic about x, y, z or an
unaligned axis (one degree of freedom each); any other joint raises
:class:`UnsupportedJoint` with its name and type.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class UnsupportedJoint(NotImplementedError):
    """A joint type the CasADi transcription does not handle."""


def _joint_axis(joint) -> tuple[str, np.ndarray]:
    """('revolute' | 'prismatic', unit axis in the joint frame) of a 1-DoF joint model."""
    name = joint.shortname()
    fixed = {"JointModelRX": ("revolute", [1, 0, 0]), "JointModelRY": ("revolute", [0, 1, 0]),
             "JointModelRZ": ("revolute", [0, 0, 1]), "JointModelPX": ("prismatic", [1, 0, 0]),
             "JointModelPY": ("prismatic", [0, 1, 0]), "JointModelPZ": ("prismatic", [0, 0, 1])}
    if name in fixed:
        kind, axis = fixed[name]
        return kind, np.array(axis, dtype=float)
    if name == "JointModelRevoluteUnaligned":
        return "revolute", np.asarray(joint.extract().axis, dtype=float)
    if name == "JointModelPrismaticUnaligned":
        return "prismatic", np.asarray(joint.extract().axis, dtype=float)
    raise UnsupportedJoint(name)


def _rot_axis(axis: np.ndarray, angle):
    """Rodrigues rotation about a constant unit axis by a symbolic angle."""
    K = ca.DM([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * ca.mtimes(K, K)


class CasadiRobot:
    """Symbolic kinematics and RNEA over a numeric ``pinocchio.Model`` (see the module docstring)."""

    def __init__(self, model):
        self.model = model
        self.nq = model.nq
        if model.nq != model.nv:
            raise UnsupportedJoint("models with nq != nv (free-flyer, spherical or planar joints)")
        self._joints = []
        for i in range(1, model.njoints):
            j = model.joints[i]
            try:
                kind, axis = _joint_axis(j)
            except UnsupportedJoint:
                raise UnsupportedJoint(
                    f"joint {model.names[i]!r} of type {j.shortname()} is not supported by the CasADi "
                    "transcription (revolute and prismatic joints only); install pinocchio with its casadi "
                    "module (conda-forge) for other joint types") from None
            M0 = model.jointPlacements[i]
            I = model.inertias[i]
            self._joints.append(dict(
                parent=model.parents[i], idx=j.idx_q, kind=kind, axis=axis,
                R0=ca.DM(M0.rotation), p0=ca.DM(M0.translation),
                mass=float(I.mass), com=ca.DM(I.lever), Ic=ca.DM(I.inertia),
            ))

    def _placements(self, q):
        """Joint placements: lambda_M_i (R, p) and world o_M_i (R, p), lists indexed by joint 1..n."""
        local, world = [None], [(ca.DM.eye(3), ca.DM.zeros(3))]
        for jt in self._joints:
            qi = q[jt["idx"]]
            if jt["kind"] == "revolute":
                R = ca.mtimes(jt["R0"], _rot_axis(jt["axis"], qi))
                p = jt["p0"]
            else:
                R = jt["R0"]
                p = jt["p0"] + ca.mtimes(jt["R0"], ca.DM(jt["axis"]) * qi)
            local.append((R, p))
            Rp, pp = world[jt["parent"]]
            world.append((ca.mtimes(Rp, R), pp + ca.mtimes(Rp, p)))
        return local, world

    def _motion(self, jt, dq):
        ax = ca.DM(jt["axis"])
        return (ca.DM.zeros(3), ax * dq) if jt["kind"] == "revolute" else (ax * dq, ca.DM.zeros(3))

    def _passes(self, q, dq, ddq, a0_lin):
        """Forward pass: local placements, spatial velocities and accelerations (joint frames)."""
        local, world = self._placements(q)
        v = [(ca.DM.zeros(3), ca.DM.zeros(3))]
        a = [(a0_lin, ca.DM.zeros(3))]
        for n, jt in enumerate(self._joints, start=1):
            R, p = local[n]
            vl, vw = v[jt["parent"]]
            al, aw = a[jt["parent"]]
            # inverse action of lambda_M_i on the parent's motion
            vl_i = ca.mtimes(R.T, vl - ca.cross(p, vw))
            vw_i = ca.mtimes(R.T, vw)
            al_i = ca.mtimes(R.T, al - ca.cross(p, aw))
            aw_i = ca.mtimes(R.T, aw)
            sl, sw = self._motion(jt, dq[jt["idx"]])
            tl, tw = self._motion(jt, ddq[jt["idx"]])
            vl_n, vw_n = vl_i + sl, vw_i + sw
            # v x (S dq): (w x s_l + v x s_w, w x s_w)
            al_n = al_i + tl + ca.cross(vw_n, sl) + ca.cross(vl_n, sw)
            aw_n = aw_i + tw + ca.cross(vw_n, sw)
            v.append((vl_n, vw_n))
            a.append((al_n, aw_n))
        return local, world, v, a

    def rnea(self, q, dq, ddq, extra=None):
        """Joint torques tau = M(q) ddq + C(q, dq) dq + g(q) [N m]. ``extra`` = (joint index
        i >= 1, mass, com, inertia about the com): one more rigid body fixed to joint i (com and
        inertia in joint i's frame; they may be CasADi symbols)."""
        g = ca.DM(-np.asarray(self.model.gravity.linear))
        local, _, v, a = self._passes(q, dq, ddq, g)
        n = len(self._joints)
        f = [None] * (n + 1)

        def body_force(m, c, Ic, vl, vw, al, aw):
            # I v and I a (Pinocchio's Inertia action), then v x* h = (w x h_l, w x h_w + v x h_l)
            hl = m * (vl - ca.cross(c, vw))
            hw = ca.mtimes(Ic, vw) + ca.cross(c, hl)
            fl = m * (al - ca.cross(c, aw))
            fw = ca.mtimes(Ic, aw) + ca.cross(c, fl)
            return [fl + ca.cross(vw, hl), fw + ca.cross(vw, hw) + ca.cross(vl, hl)]

        for i, jt in enumerate(self._joints, start=1):
            f[i] = body_force(jt["mass"], jt["com"], jt["Ic"], *v[i], *a[i])
            if extra is not None and extra[0] == i:
                fe = body_force(*extra[1:], *v[i], *a[i])
                f[i] = [f[i][0] + fe[0], f[i][1] + fe[1]]
        tau = [None] * n
        for i in range(n, 0, -1):
            jt = self._joints[i - 1]
            fl, fw = f[i]
            ax = ca.DM(jt["axis"])
            tau[i - 1] = ca.dot(ax, fw) if jt["kind"] == "revolute" else ca.dot(ax, fl)
            par = jt["parent"]
            if par > 0:
                R, p = local[i]
                Rf = ca.mtimes(R, fl)
                f[par][0] = f[par][0] + Rf
                f[par][1] = f[par][1] + ca.mtimes(R, fw) + ca.cross(p, Rf)
        out = [None] * self.nq
        for i, jt in enumerate(self._joints):
            out[jt["idx"]] = tau[i]
        return ca.vertcat(*out)

    def frame_kinematics(self, frame_id: int, q, dq, ddq):
        """World-aligned (position, rotation, velocity, omega, classical acceleration, alpha)
        of a frame's origin."""
        frame = self.model.frames[frame_id]
        i = frame.parentJoint
        _, world, v, a = self._passes(q, dq, ddq, ca.DM.zeros(3))
        Ri, pi = world[i]
        Rf, r = ca.DM(frame.placement.rotation), ca.DM(frame.placement.translation)
        vl, vw = v[i]
        al, aw = a[i]
        v_r = vl + ca.cross(vw, r)
        pos = pi + ca.mtimes(Ri, r)
        rot = ca.mtimes(Ri, Rf)
        vel = ca.mtimes(Ri, v_r)
        omega = ca.mtimes(Ri, vw)
        acc = ca.mtimes(Ri, al + ca.cross(aw, r) + ca.cross(vw, v_r))
        alpha = ca.mtimes(Ri, aw)
        return pos, rot, vel, omega, acc, alpha


def rigid_body_torques(rotation, vel, omega, acc, alpha, dq, mass, com, inertia_com, gravity):
    r"""Joint torques [N m] that carry a rigid body fixed to a frame: tau = J^T w.

    The frame's origin R moves with the world-aligned classical velocity ``vel``, acceleration
    ``acc``, angular velocity ``omega`` and acceleration ``alpha`` (functions of q, dq, ddq; CasADi
    SX) and has the orientation ``rotation``; the body has ``mass`` [kg], its centre of mass at
    ``com`` and the inertia ``inertia_com`` about it (3x3), both in the frame's axes. Newton-Euler
    about R, world axes, with c = rotation com and I = rotation inertia_com rotation^T:

    .. math::

        f = m (a_R + \alpha \times c + \omega \times (\omega \times c) - g), \qquad
        n_R = I \alpha + \omega \times (I \omega) + c \times f

    and the wrench (f, n_R) maps to the joints through the frame's world-aligned Jacobian
    J = d(vel, omega)/d(dq) (exact: both are linear in dq)."""
    c = ca.mtimes(rotation, com)
    a_com = acc + ca.cross(alpha, c) + ca.cross(omega, ca.cross(omega, c))
    f = mass * (a_com - gravity)
    inertia = ca.mtimes([rotation, inertia_com, rotation.T])
    n = ca.mtimes(inertia, alpha) + ca.cross(omega, ca.mtimes(inertia, omega)) + ca.cross(c, f)
    J = ca.jacobian(ca.vertcat(vel, omega), dq)
    return ca.mtimes(J.T, ca.vertcat(f, n))


def _pinocchio_casadi():
    try:
        import pinocchio.casadi as cpin  # noqa: F401

        return cpin
    except ImportError:
        return None


def robot_functions(model, frame_id: int, backend: str = "auto") -> dict:
    """CasADi Functions ``rnea(q, dq, ddq) -> tau``, ``frame(q, dq, ddq) -> (p, R, v, omega,
    a, alpha)`` (world-aligned classical quantities of ``frame_id``) and ``rnea_load(q, dq, ddq,
    m, c, I) -> tau``: the torques with one more rigid body fixed to the frame (mass m [kg],
    centre of mass c and inertia I about it in the frame's axes; transcription: inside the RNEA
    of the frame's joint, pinocchio.casadi: :func:`rigid_body_torques`).

    ``backend``: "pinocchio" (``pinocchio.casadi``), "transcription" (this module) or "auto"
    (the first available)."""
    cpin = _pinocchio_casadi() if backend in ("auto", "pinocchio") else None
    if backend == "pinocchio" and cpin is None:
        raise ImportError("pinocchio.casadi is not available in this pinocchio build")
    n = model.nq
    q, dq, ddq = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("ddq", n)
    m, c, Ic = ca.SX.sym("m"), ca.SX.sym("c", 3), ca.SX.sym("I", 3, 3)
    if cpin is not None:
        import pinocchio as pin

        cmodel = cpin.Model(model)
        cdata = cmodel.createData()
        tau = cpin.rnea(cmodel, cdata, q, dq, ddq)
        cpin.forwardKinematics(cmodel, cdata, q, dq, ddq)
        cpin.updateFramePlacements(cmodel, cdata)
        M = cdata.oMf[frame_id]
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        vel = cpin.getFrameVelocity(cmodel, cdata, frame_id, ref)
        acc = cpin.getFrameClassicalAcceleration(cmodel, cdata, frame_id, ref)
        out = (M.translation, M.rotation, vel.linear, vel.angular, acc.linear, acc.angular)
        used = "pinocchio.casadi"
        tau_load = tau + rigid_body_torques(out[1], *out[2:], dq, m, c, Ic, ca.DM(np.asarray(model.gravity.linear)))
    else:
        rob = CasadiRobot(model)
        tau = rob.rnea(q, dq, ddq)
        out = rob.frame_kinematics(frame_id, q, dq, ddq)
        used = "transcription"
        fp = model.frames[frame_id].placement  # the frame in its joint's frame
        Rf = ca.DM(fp.rotation)
        tau_load = rob.rnea(q, dq, ddq, (model.frames[frame_id].parentJoint, m, ca.DM(fp.translation) + ca.mtimes(Rf, c),
                                         ca.mtimes([Rf, Ic, Rf.T])))
    return {
        "rnea": ca.Function("rnea", [q, dq, ddq], [tau], ["q", "dq", "ddq"], ["tau"]),
        "rnea_load": ca.Function("rnea_load", [q, dq, ddq, m, c, Ic], [tau_load], ["q", "dq", "ddq", "m", "c", "I"], ["tau"]),
        "frame": ca.Function("frame", [q, dq, ddq], list(out), ["q", "dq", "ddq"], ["p", "R", "v", "omega", "a", "alpha"]),
        "backend": used,
    }
