r"""The Franka Emika Panda holding the tray: Pinocchio model, tray frame, payload and limits.

Model. The Panda URDF of ``example-robot-data`` (installed by the PyPI package
``example-robot-data``, whose wheel ships the URDFs under ``cmeel.prefix/share``) is loaded
with Pinocchio; the two finger joints are locked closed (``buildReducedModel``), so the model
has the 7 arm joints and the Franka Hand stays mounted as a rigid mass on the flange.

Tray frame. A frame ``tray`` is fixed to the flange ``panda_link8`` at ``tray_offset`` [m] along
the flange's z axis, with the flange's orientation: its origin is R, the centre of the object's
base, and its z axis is the tray normal n. The tray must face up, so the motion starts from a
configuration with the flange axis vertical and pointing up (:func:`ready_configuration`).

Payload. The tray plate (a thin square of ``tray_mass`` [kg] and side ``tray_side`` [m], its
centre at R) and the object (uniform cylinder of :class:`~toptray.model.Cylinder`, centre of
mass at R + (h/2) n) are added to the inertia of joint 7, expressed in the joint-7 frame.

Limits. :data:`PANDA_LIMITS` are Franka's published joint limits of the Panda (FER), from the
"Robot and interface specifications" / control-parameters tables of the Franka Control Interface
documentation (frankaemika.github.io/docs/control_parameters.html, Panda values; libfranka's
newest releases list FR3 values instead). The Cartesian limits there are the tray-level
:class:`~toptray.model.Limits` a user passes separately.
"""

from __future__ import annotations

import functools
import glob
import os
import sys
from dataclasses import dataclass, field

import numpy as np

from ..model import Cylinder

FLANGE_FRAME = "panda_link8"
TRAY_FRAME = "tray"
#: default distance of the object's base centre above the flange along the flange axis [m]
DEFAULT_TRAY_OFFSET = 0.05
DEFAULT_TRAY_MASS = 0.3  # kg: a 2 mm aluminium plate of 0.2 m x 0.2 m plus its adapter
DEFAULT_TRAY_SIDE = 0.2  # m


@dataclass(frozen=True)
class JointLimits:
    """Joint limits of a 7-DoF arm, per joint (SI units: rad, rad/s, rad/s^2, rad/s^3, N m, N m/s)."""

    position_min: np.ndarray
    position_max: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    torque: np.ndarray
    torque_rate: np.ndarray
    source: str = ""

    def scaled(self, **factors) -> "JointLimits":
        """A copy with some of the symmetric limits multiplied by a factor (e.g. velocity=0.5)."""
        kw = {k: getattr(self, k) for k in ("position_min", "position_max", "velocity", "acceleration", "jerk", "torque", "torque_rate")}
        for k, f in factors.items():
            kw[k] = kw[k] * f
        return JointLimits(**kw, source=self.source + (f" (scaled: {factors})" if factors else ""))


PANDA_LIMITS = JointLimits(
    position_min=np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]),
    position_max=np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]),
    velocity=np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]),
    acceleration=np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]),
    jerk=np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]),
    torque=np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]),
    torque_rate=np.full(7, 1000.0),
    source="Franka Control Interface documentation, control parameters of the Panda (FER)",
)

#: Seed of the ready configuration with the tray facing up (flange axis vertical), R at about
#: (0.29, 0, 0.37) m in front of the robot. The Panda's wrist cannot point the flange up in the
#: x-z plane (joint 6 would pass its lower limit), so the arm reaches round from the side. Found
#: by a seeded search over random level-tray configurations maximising the smallest joint-limit
#: distance along four test lines (0.5 m at +22.5 deg, 0.5 m along x, 0.3 m along y, 0.36 m
#: down-forward): 0.27 rad. :func:`ready_configuration` refines it to an exactly level tray.
READY_SEED = np.array([-1.25, 0.568, 0.839, -2.78, 1.476, 0.414, -2.236])


def urdf_path() -> str:
    """Path of the Panda URDF shipped by the ``example-robot-data`` wheel."""
    roots = {sys.prefix, sys.base_prefix, *sys.path}
    for root in roots:
        for pattern in ("cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf",
                        "lib/python*/site-packages/cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf",
                        "share/example-robot-data/robots/panda_description/urdf/panda.urdf"):
            hits = glob.glob(os.path.join(root, pattern))
            if hits:
                return hits[0]
    raise FileNotFoundError("the Panda URDF of example-robot-data was not found (pip install example-robot-data)")


def payload_inertia(body: Cylinder | None, tray_mass: float = DEFAULT_TRAY_MASS, tray_side: float = DEFAULT_TRAY_SIDE):
    """Inertia of tray plate + object about R in the tray frame, as a ``pinocchio.Inertia``
    (``body`` None: the tray plate alone)."""
    import pinocchio as pin

    I_tray = pin.Inertia(
        tray_mass, np.zeros(3),
        np.diag([tray_mass * tray_side**2 / 12, tray_mass * tray_side**2 / 12, tray_mass * tray_side**2 / 6]),
    )
    if body is None:
        return I_tray
    I_obj = pin.Inertia(body.mass, np.array([0.0, 0.0, body.com_height]), body.inertia_com)
    return I_obj + I_tray


@dataclass
class PandaTray:
    """The Panda with the tray: ``model`` (pinocchio.Model, 7 joints, payload included),
    ``tray_frame`` id, the flange-to-tray ``tray_offset`` [m], the object ``body`` on the tray
    (None: the tray plate alone), the joint ``limits`` and the plate's mass [kg] and side [m]."""

    model: object
    tray_frame: int
    tray_offset: float
    body: Cylinder | None
    limits: JointLimits = field(default_factory=lambda: PANDA_LIMITS)
    tray_mass: float = DEFAULT_TRAY_MASS
    tray_side: float = DEFAULT_TRAY_SIDE

    def without_object(self) -> "PandaTray":
        """The same robot and tray with no object on the tray (the robot NLP adds the object's
        dynamics from parameters: ``rnea_load`` of :func:`toptray.robot.casadi_dynamics.robot_functions`)."""
        return load_panda(None, self.tray_offset, self.tray_mass, self.tray_side, self.limits)

    @property
    def nq(self) -> int:
        return self.model.nq

    def data(self):
        return self.model.createData()


@functools.lru_cache(maxsize=8)
def _arm_model():
    import pinocchio as pin

    full = pin.buildModelFromUrdf(urdf_path())
    lock = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    return pin.buildReducedModel(full, lock, pin.neutral(full))


def load_panda(body: Cylinder | None, tray_offset: float = DEFAULT_TRAY_OFFSET, tray_mass: float = DEFAULT_TRAY_MASS,
               tray_side: float = DEFAULT_TRAY_SIDE, limits: JointLimits = PANDA_LIMITS) -> PandaTray:
    """The Panda model with the tray frame and the payload of ``body`` on its tray (None: the
    tray plate alone)."""
    import pinocchio as pin

    model = pin.Model(_arm_model())
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    placement = flange.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, tray_offset]))
    model.addFrame(pin.Frame(TRAY_FRAME, flange.parentJoint, placement, pin.FrameType.OP_FRAME))
    model.inertias[flange.parentJoint] = model.inertias[flange.parentJoint] + placement.act(payload_inertia(body, tray_mass, tray_side))
    # the published limits replace the URDF's
    model.lowerPositionLimit, model.upperPositionLimit = limits.position_min.copy(), limits.position_max.copy()
    model.velocityLimit, model.effortLimit = limits.velocity.copy(), limits.torque.copy()
    return PandaTray(model, model.getFrameId(TRAY_FRAME), tray_offset, body, limits, tray_mass, tray_side)


#: ready configurations computed so far, by (tray offset, position limits) (see ready_configuration)
_READY: dict = {}


def ready_configuration(robot: PandaTray) -> np.ndarray:
    """The default start: :data:`READY_SEED` refined by IK to an exactly level tray at R's
    position in the x-z plane (y = 0). Computed once per tray offset and joint position limits
    (the kinematics do not depend on the payload)."""
    from .ik import solve_ik, tray_pose

    lim = robot.limits
    key = (robot.tray_offset, tuple(lim.position_min), tuple(lim.position_max))
    if key not in _READY:
        p, _ = tray_pose(robot, READY_SEED)
        _READY[key], _ = solve_ik(robot, [p[0], 0.0, p[2]], (0.0, 0.0, 1.0), READY_SEED)
    return _READY[key].copy()

