r"""The planned motion of the tray: sampling, 1 kHz CSV export.

Kinematics. The base centre R moves on the line, p(t) = start + s(t) u, with the progress
s(t) a :class:`~toptray.piecewise.JerkSegments`. The tray orientation is a lean phi(t) about
the horizontal axis k = z x u_h (phi > 0 tilts the normal towards the motion) composed with a
roll psi(t) about the horizontal line direction e = u_h:

.. math::

    R(t) = \mathrm{Rot}(k, \varphi)\,\mathrm{Rot}(e, \psi), \qquad
    \omega = \dot\varphi\,k + \dot\psi\,w, \quad w = \mathrm{Rot}(k,\varphi)\,e,

    \alpha = \ddot\varphi\,k + \ddot\psi\,w + \dot\varphi\dot\psi\,(k \times w), \qquad
    \dot\alpha = \dddot\varphi\,k + \dddot\psi\,w + (2\ddot\psi\dot\varphi + \dot\psi\ddot\varphi)(k\times w)
                 + \dot\psi\dot\varphi^2\,k\times(k\times w)

(world vectors; all in SI units). The tray's z axis is its normal; the quaternion
(w, x, y, z) is that of R(t).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np

from .piecewise import JerkSegments

#: Sample period of the exported trajectory [s] (the Panda's 1 kHz control rate).
SAMPLE_PERIOD = 1e-3

CSV_COLUMNS = (
    "t,x,y,z,qw,qx,qy,qz,"
    "vx,vy,vz,ax,ay,az,jx,jy,jz,"
    "omega_x,omega_y,omega_z,alpha_x,alpha_y,alpha_z"
).split(",")


def sample_times(duration: float, period: float = SAMPLE_PERIOD) -> np.ndarray:
    """0, period, 2 period, ... and a last sample at ``duration`` exactly."""
    n = int(np.ceil(duration / period - 1e-6))
    t = np.arange(n) * period
    return np.append(t, duration)


def _rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) about a fixed unit axis."""
    kx, ky, kz = axis
    K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    pw, px, py, pz = p.T
    qw, qx, qy, qz = q.T
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


@dataclass
class Samples:
    """Trajectory samples; every array has the sample index first.

    t (N,) [s]; position, velocity, acceleration, jerk of R (N, 3) [m, m/s, m/s^2, m/s^3];
    quaternion (N, 4) (w, x, y, z); rotation (N, 3, 3); omega, alpha, angular_jerk (N, 3)
    [rad/s, rad/s^2, rad/s^3]; all world frame.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    quaternion: np.ndarray
    rotation: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    angular_jerk: np.ndarray


@dataclass
class Trajectory:
    """A rest-to-rest transport along a line with the tray lean/roll (see module docstring)."""

    start: np.ndarray
    direction: np.ndarray
    progress: JerkSegments
    lean_axis: np.ndarray
    roll_axis: np.ndarray
    lean: JerkSegments | None = None
    roll: JerkSegments | None = None

    @property
    def duration(self) -> float:
        return self.progress.duration

    def _angle(self, sig: JerkSegments | None, t: np.ndarray, order: int) -> np.ndarray:
        if sig is None:
            return np.zeros_like(t)
        return sig.evaluate(t, order)

    def sample(self, t) -> Samples:
        """Evaluate the motion at times t [s] (clamped to [0, duration])."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u = self.direction
        s = [self.progress.evaluate(t, k) for k in range(4)]
        pos = self.start + s[0][:, None] * u
        vel, acc, jerk = (s[k][:, None] * u for k in (1, 2, 3))

        phi = [self._angle(self.lean, t, k) for k in range(4)]
        psi = [self._angle(self.roll, t, k) for k in range(4)]
        k, e = self.lean_axis, self.roll_axis
        R1 = _rodrigues(k, phi[0])
        R = R1 @ _rodrigues(e, psi[0])
        w = R1 @ e  # (N, 3)
        kxw = np.cross(k, w)
        kxkxw = np.cross(k, kxw)
        col = lambda x: x[:, None]  # noqa: E731
        omega = col(phi[1]) * k + col(psi[1]) * w
        alpha = col(phi[2]) * k + col(psi[2]) * w + col(phi[1] * psi[1]) * kxw
        ang_jerk = (
            col(phi[3]) * k
            + col(psi[3]) * w
            + col(2.0 * psi[2] * phi[1] + psi[1] * phi[2]) * kxw
            + col(psi[1] * phi[1] ** 2) * kxkxw
        )
        q1 = np.column_stack([np.cos(phi[0] / 2), np.sin(phi[0] / 2)[:, None] * k])
        q2 = np.column_stack([np.cos(psi[0] / 2), np.sin(psi[0] / 2)[:, None] * e])
        quat = _quat_mul(q1, q2)
        return Samples(t, pos, vel, acc, jerk, quat, R, omega, alpha, ang_jerk)

    def sample_1khz(self) -> Samples:
        return self.sample(sample_times(self.duration))

    def to_csv(self, path: str | os.PathLike, samples: Samples | None = None) -> None:
        """Write the 1 kHz samples as CSV (columns :data:`CSV_COLUMNS`), atomically: the file
        appears only once it is complete."""
        smp = samples if samples is not None else self.sample_1khz()
        write_csv(path, smp)


def samples_table(smp: Samples) -> np.ndarray:
    return np.column_stack(
        [
            smp.t,
            smp.position,
            smp.quaternion,
            smp.velocity,
            smp.acceleration,
            smp.jerk,
            smp.omega,
            smp.alpha,
        ]
    )


def atomic_write(path: str | os.PathLike, write, binary: bool = False) -> None:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it into place.

    Nothing is left at ``path`` (or beside it) when writing fails."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".toptray-", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_csv(path: str | os.PathLike, smp: Samples) -> None:
    table = samples_table(smp)
    fmt = ["%.17g"] + ["%.15g"] * (table.shape[1] - 1)

    def write(f):
        f.write(",".join(CSV_COLUMNS) + "\n")
        np.savetxt(f, table, fmt=fmt, delimiter=",")

    atomic_write(path, write)
