"""The problem data: the object on the tray, the motion limits and the transport task.

Units are SI throughout (m, s, kg, rad). The world frame has z up; gravity is
``(0, 0, -GRAVITY)``. All classes validate their input on construction and raise
:class:`toptray.errors.InvalidInput` naming the bad value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import InvalidInput

#: Standard gravity [m/s^2].
GRAVITY = 9.81

#: Density of aluminium [kg/m^3] (the paper's test object).
ALUMINIUM_DENSITY = 2700.0

#: Default friction coefficient object/tray. The paper does not state one; 0.5 is a typical
#: value for aluminium on a rubber- or plastic-coated tray and keeps the paper's slender
#: cylinder tipping long before it slides (mu g = 4.9 m/s^2 against g r/(h/2) = 0.78 m/s^2).
DEFAULT_FRICTION = 0.5

#: Smallest normal force kept as a fraction of m g, so that "no lift" (F_n > 0) holds
#: strictly and survives 1 kHz sampling; ``--margin F`` raises it to F.
MIN_NORMAL_FRACTION = 0.01


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise InvalidInput(f"{name} must be a positive finite number, got {value!r}")
    return v


def _vector3(name: str, value) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be three numbers, got {value!r}") from None
    if v.shape != (3,):
        raise InvalidInput(f"{name} must be three numbers, got {value!r}")
    if not np.all(np.isfinite(v)):
        raise InvalidInput(f"{name} must be finite, got {tuple(v.tolist())}")
    return v


@dataclass(frozen=True)
class Cylinder:
    """A uniform solid cylinder standing on its base on the tray.

    Attributes:
        radius: base radius r [m].
        height: height h [m].
        mass: m [kg]; default aluminium, rho * pi * r^2 * h.
        friction: Coulomb friction coefficient mu between base and tray [-].

    Body frame: origin at the base centre R, z along the axis (the tray normal while the
    object stands). Centre of mass at z = h/2. Inertia about the centre of mass:
    I_x = I_y = m (3 r^2 + h^2) / 12, I_z = m r^2 / 2; about a base diameter through R:
    I_R = m (r^2/4 + h^2/3).
    """

    radius: float
    height: float
    mass: float | None = None
    friction: float = DEFAULT_FRICTION

    def __post_init__(self):
        object.__setattr__(self, "radius", _positive("radius", self.radius))
        object.__setattr__(self, "height", _positive("height", self.height))
        if self.mass is None:
            object.__setattr__(
                self, "mass", ALUMINIUM_DENSITY * math.pi * self.radius**2 * self.height
            )
        object.__setattr__(self, "mass", _positive("mass", self.mass))
        object.__setattr__(self, "friction", _positive("friction", self.friction))

    @classmethod
    def symbolic(cls, radius, height, friction) -> "Cylinder":
        """A cylinder whose dimensions are CasADi symbols (for parametric optimization
        problems); validation is skipped and ``mass`` is left unset (mass cancels out of every
        contact margin)."""
        obj = object.__new__(cls)
        for name, val in (("radius", radius), ("height", height), ("mass", None), ("friction", friction)):
            object.__setattr__(obj, name, val)
        return obj

    @property
    def com_height(self) -> float:
        """Height of the centre of mass above the base centre, h/2 [m]."""
        return 0.5 * self.height

    @property
    def gyration_sq(self) -> tuple[float, float, float]:
        """Diagonal of I_O / m in the body frame [m^2] (inertia about the centre of mass)."""
        r, h = self.radius, self.height
        k_xy = (3.0 * r * r + h * h) / 12.0
        return (k_xy, k_xy, 0.5 * r * r)

    @property
    def inertia_com(self) -> np.ndarray:
        """Inertia tensor about the centre of mass in the body frame [kg m^2]."""
        return self.mass * np.diag(self.gyration_sq)

    @property
    def inertia_base(self) -> float:
        """I_R: inertia about a diameter of the base through R [kg m^2]."""
        r, h = self.radius, self.height
        return self.mass * (r * r / 4.0 + h * h / 3.0)

    def support_radius(self, margin: float = 0.0) -> float:
        """Radius of the disc the centre of pressure must stay in, (1 - margin) r [m]."""
        return (1.0 - margin) * self.radius

    def describe(self) -> str:
        return (
            f"cylinder r = {self.radius * 1e3:.1f} mm, h = {self.height * 1e3:.1f} mm, "
            f"m = {self.mass:.4g} kg, mu = {self.friction:.3g}"
        )


@dataclass(frozen=True)
class Limits:
    """Motion limits of the tray (the paper's values by default).

    Translation of the base centre R (Euclidean norms of the world vectors):
    velocity [m/s], acceleration [m/s^2], jerk [m/s^3]. Rotation of the tray
    (norms of angular velocity, acceleration and its derivative): [rad/s], [rad/s^2],
    [rad/s^3].
    """

    velocity: float = 0.6
    acceleration: float = 13.0
    jerk: float = 6500.0
    angular_velocity: float = 2.61
    angular_acceleration: float = 9.0
    angular_jerk: float = 6000.0

    def __post_init__(self):
        for name in (
            "velocity",
            "acceleration",
            "jerk",
            "angular_velocity",
            "angular_acceleration",
            "angular_jerk",
        ):
            object.__setattr__(self, name, _positive(name.replace("_", " ") + " limit", getattr(self, name)))


#: The paper's experiment: 0.5 m at pi/8 upwards in the x-z plane.
PAPER_DELTA = (0.5 * math.cos(math.pi / 8), 0.0, 0.5 * math.sin(math.pi / 8))


@dataclass(frozen=True)
class Task:
    """Carry ``body`` from ``start`` to ``start + delta`` along the straight line, rest to rest.

    The tray is level at both ends. ``margin`` F in [0, 1) keeps the centre of pressure
    within (1 - F) r, the friction force within (1 - F) mu F_n, and F_n >= max(F, 0.01) m g.
    """

    delta: np.ndarray
    body: Cylinder
    limits: Limits = field(default_factory=Limits)
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    margin: float = 0.0

    def __post_init__(self):
        if not isinstance(self.body, Cylinder):
            raise InvalidInput(f"body must be a toptray.Cylinder, got {type(self.body).__name__}")
        if not isinstance(self.limits, Limits):
            raise InvalidInput(f"limits must be a toptray.Limits, got {type(self.limits).__name__}")
        delta = _vector3("delta", self.delta)
        if np.linalg.norm(delta) < 1e-9:
            raise InvalidInput(f"delta must be a non-zero displacement, got {tuple(delta.tolist())}")
        object.__setattr__(self, "delta", delta)
        object.__setattr__(self, "start", _vector3("start", self.start))
        try:
            margin = float(self.margin)
        except (TypeError, ValueError):
            raise InvalidInput(f"margin must be a number in [0, 1), got {self.margin!r}") from None
        if not (math.isfinite(margin) and 0.0 <= margin < 1.0):
            raise InvalidInput(f"margin must be a number in [0, 1), got {self.margin!r}")
        object.__setattr__(self, "margin", margin)

    @property
    def distance(self) -> float:
        """Length of the line [m]."""
        return float(np.linalg.norm(self.delta))

    @property
    def direction(self) -> np.ndarray:
        """Unit vector u along the line (world)."""
        return self.delta / self.distance

    @property
    def elevation(self) -> float:
        """Angle theta of the line above the horizontal [rad], in [-pi/2, pi/2]."""
        u = self.direction
        return math.atan2(u[2], math.hypot(u[0], u[1]))

    @property
    def horizontal_direction(self) -> np.ndarray | None:
        """Unit horizontal vector u_h of the line's vertical plane, None for a vertical line."""
        u = self.direction
        hnorm = math.hypot(u[0], u[1])
        if hnorm < 1e-9:
            return None
        return np.array([u[0] / hnorm, u[1] / hnorm, 0.0])

    @property
    def lean_axis(self) -> np.ndarray:
        """Horizontal axis k = z x u_h; a positive rotation about it leans the tray normal
        towards the direction of motion (the waiter's lean). World x-axis lean
        (about y) for a vertical line."""
        uh = self.horizontal_direction
        if uh is None:
            uh = np.array([1.0, 0.0, 0.0])
        return np.cross([0.0, 0.0, 1.0], uh)

    @property
    def min_normal_fraction(self) -> float:
        """Lower bound on F_n / (m g) used when planning."""
        return max(self.margin, MIN_NORMAL_FRACTION)

    def replace(self, **changes) -> "Task":
        return replace(self, **changes)


def paper_task(radius: float = 0.008, height: float = 0.2, **kwargs) -> Task:
    """The seed paper's experiment (0.5 m at pi/8 upwards, aluminium cylinder, paper limits)."""
    body_kwargs = {k: kwargs.pop(k) for k in ("mass", "friction") if k in kwargs}
    return Task(delta=np.array(PAPER_DELTA), body=Cylinder(radius, height, **body_kwargs), **kwargs)
