r"""Contact wrench and contact margins of an object held fixed on a moving tray (3D Newton–Euler).

Frames and symbols (SI units):

* World frame W: z up, gravity ``g = (0, 0, -9.81)`` m/s^2.
* Tray frame T: origin at R, the centre of the object's base; its columns in W form the
  rotation ``rotation`` (3x3); the third column ``n`` is the tray normal, the first two span the
  tray plane. The tray rotates about R.
* ``omega``, ``alpha``: angular velocity and acceleration of the tray (world vectors, rad/s,
  rad/s^2). ``accel``: acceleration a_R of R (world vector, m/s^2).
* The object is assumed rigidly attached to the tray (it is, as long as every margin is >= 0).
  Its centre of mass is O = R + c n with c = h/2; I_O its inertia about O (body = tray axes).

Newton–Euler, written per unit mass (mass cancels out of every margin):

.. math::

    a_O &= a_R + \alpha \times (O-R) + \omega \times (\omega \times (O-R)) \\
    f &= F/m = a_O - g \qquad\text{(force the tray must supply)}\\
    \mu_R &= M_R/m = (I_O/m)\,\alpha + \omega \times ((I_O/m)\,\omega) + (O-R) \times f

In the tray frame with F_n = f_z m, the centre of pressure s and the torsion tau_n satisfy
``s x F_n n + tau_n n = M_R``, so ``s = (-mu_y, mu_x) / f_z`` and ``tau_n = m mu_z``.

Contact conditions (each margin is dimensionless, **>= 0 means safe**):

1. no lift:      f_z >= lambda g                       -> ``lift = f_z / g - lambda``
2. no tipping:   |s| <= rho = (1 - F) r                -> ``tipping = ((rho f_z)^2 - mu_x^2 - mu_y^2) / (g r)^2``
3. no sliding:   |f_t| <= mu' f_z, mu' = (1 - F) mu    -> ``sliding = ((mu' f_z)^2 - f_x^2 - f_y^2) / g^2``
4. no spinning:  |tau_n| <= (2/3) mu' r F_n            -> ``torsion = ((2/3 mu' r f_z)^2 - mu_z^2) / (g r)^2``

The squared forms are smooth (for the optimizer); with the lift condition f_z > 0 they are
equivalent to the norm forms. The functions use only arithmetic on vector components, so the
same code evaluates on numpy arrays (any leading batch shape, e.g. 1 kHz samples) and on CasADi
SX/MX symbols, which the optimizer uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .model import GRAVITY, Cylinder

try:  # casadi is a runtime dependency; keep the import local to the type test
    import casadi as _ca

    _CASADI_TYPES: tuple = (_ca.SX, _ca.MX, _ca.DM)
except ImportError:  # pragma: no cover
    _CASADI_TYPES = ()


def _is_casadi(x) -> bool:
    return bool(_CASADI_TYPES) and isinstance(x, _CASADI_TYPES)


def _vec(v) -> list:
    """The three components of a world vector: ``v[..., i]`` (numpy) or ``v[i]`` (CasADi)."""
    if _is_casadi(v):
        return [v[i] for i in range(3)]
    a = np.asarray(v, dtype=float)
    return [a[..., i] for i in range(3)]


def _mat(m) -> list:
    """Rows of a 3x3 matrix as component lists (numpy batch ``(..., 3, 3)`` or CasADi)."""
    if _is_casadi(m):
        return [[m[i, j] for j in range(3)] for i in range(3)]
    a = np.asarray(m, dtype=float)
    return [[a[..., i, j] for j in range(3)] for i in range(3)]


def _to_tray(rot_rows, v) -> list:
    """Components of world vector v in the tray frame: R^T v (rot_rows are rows of R)."""
    return [sum(rot_rows[i][j] * v[i] for i in range(3)) for j in range(3)]


def _sqrt(x):
    return _ca.sqrt(x) if _is_casadi(x) else np.sqrt(x)


@dataclass
class ContactState:
    """Specific contact force and moment in the tray frame and the derived contact margins.

    ``force`` = f = F/m [m/s^2] and ``moment`` = mu_R = M_R/m [m^2/s^2], both as
    (x, y, z) tray-frame components; margins as in the module docstring (>= 0 safe).
    """

    force: tuple
    moment: tuple
    lift: Any
    tipping: Any
    sliding: Any
    torsion: Any

    @property
    def normal(self):
        """f_z = F_n / m [m/s^2]."""
        return self.force[2]

    def margins(self) -> dict:
        return {"lift": self.lift, "tipping": self.tipping, "sliding": self.sliding, "torsion": self.torsion}

    # numpy-only conveniences (use square roots, not smooth at zero)
    def cop(self):
        """Centre of pressure (s_x, s_y) in the tray plane [m]."""
        fx, fy, fz = self.force
        mx, my, _ = self.moment
        return (-my / fz, mx / fz)

    def cop_ratio(self, radius: float):
        """|s| / r."""
        sx, sy = self.cop()
        return _sqrt(sx * sx + sy * sy) / radius

    def friction_ratio(self, friction: float):
        """|f_t| / (mu f_n)."""
        fx, fy, fz = self.force
        return _sqrt(fx * fx + fy * fy) / (friction * fz)


def contact_state(
    body: Cylinder,
    rotation,
    omega,
    alpha,
    accel,
    margin: float = 0.0,
    min_normal_fraction: float = 0.0,
) -> ContactState:
    """Contact wrench and margins for the tray state (see the module docstring).

    Args:
        body: the object (a :class:`~toptray.model.Cylinder`).
        rotation: tray orientation, 3x3, columns = tray axes in world; numpy ``(..., 3, 3)``
            or a CasADi 3x3.
        omega, alpha: tray angular velocity [rad/s] and acceleration [rad/s^2], world.
        accel: acceleration of the base centre R [m/s^2], world.
        margin: F in [0, 1): shrinks the support radius and friction coefficient by (1 - F).
        min_normal_fraction: lambda, the smallest admissible F_n / (m g).
    """
    rows = _mat(rotation)
    w = _to_tray(rows, _vec(omega))
    al = _to_tray(rows, _vec(alpha))
    a = _vec(accel)
    a_minus_g = _to_tray(rows, [a[0], a[1], a[2] + GRAVITY])

    c = body.com_height
    kx, ky, kz = body.gyration_sq
    wx, wy, wz = w
    ax, ay, az = al

    # f = (a_R - g) + alpha x (0,0,c) + omega x (omega x (0,0,c)), tray frame
    fx = a_minus_g[0] + c * ay + c * wx * wz
    fy = a_minus_g[1] - c * ax + c * wy * wz
    fz = a_minus_g[2] - c * (wx * wx + wy * wy)

    # mu_R = K alpha + omega x (K omega) + (0,0,c) x f
    mx = kx * ax + (kz - ky) * wy * wz - c * fy
    my = ky * ay + (kx - kz) * wz * wx + c * fx
    mz = kz * az + (ky - kx) * wx * wy

    rho = body.support_radius(margin)
    mu = (1.0 - margin) * body.friction
    g, r = GRAVITY, body.radius
    lift = fz / g - min_normal_fraction
    tipping = ((rho * fz) ** 2 - mx * mx - my * my) / (g * r) ** 2
    sliding = ((mu * fz) ** 2 - fx * fx - fy * fy) / g**2
    torsion = ((2.0 / 3.0 * mu * r * fz) ** 2 - mz * mz) / (g * r) ** 2
    return ContactState((fx, fy, fz), (mx, my, mz), lift, tipping, sliding, torsion)


def eq2_as_printed(body: Cylinder, theta, phi, omega, alpha):
    r"""The paper's Eq. 2 exactly as printed: the largest translational acceleration [m/s^2].

    .. math::

        \|a\| = \frac{I\|\alpha\|/m + \tfrac{h}{2}\|g\|\sin\varphi + r\|g\|\cos\varphi
                     - r\|\omega\|^2 h/2}
                    {\tfrac{h}{2}\cos\theta\cos\varphi - \tfrac{h}{2}\sin\varphi\sin\theta
                     - r\sin\varphi\cos\theta - r\cos\varphi\sin\theta}

    with I = I_R (about a base diameter), theta the line's elevation, phi the tray lean
    (positive towards the direction of motion), omega the lean rate.

    **Sign convention.** The formula is the rear-edge tipping limit exactly when ``alpha``
    is the angular acceleration measured *against* the lean, alpha = -d^2 phi/dt^2 (the arc
    arrow of the paper's Fig. 2a). Passing the lean's own acceleration d^2 phi/dt^2 (the sense
    of the paper's Table 1) flips the inertia term and overstates the limit by
    2 I_R |phi''| / m. The ``alpha`` argument is used as given, signed (the printed
    ``||alpha||`` is read as the signed component about the lean axis).
    """
    g, r, c = GRAVITY, body.radius, body.com_height
    num = body.inertia_base * alpha / body.mass + c * g * np.sin(phi) + r * g * np.cos(phi) - r * omega**2 * c
    den = (
        c * np.cos(theta) * np.cos(phi)
        - c * np.sin(phi) * np.sin(theta)
        - r * np.sin(phi) * np.cos(theta)
        - r * np.cos(phi) * np.sin(theta)
    )
    return num / den
