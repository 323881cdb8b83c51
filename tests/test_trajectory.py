"""Trajectory sampling: derivatives consistent, CSV layout as in the contract."""

import numpy as np
import pytest

from toptray.piecewise import JerkSegments
from toptray.trajectory import CSV_COLUMNS, Trajectory, sample_times


def wobble(amplitude, seed):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.05, 0.2, 8)
    j = rng.normal(size=8) * amplitude
    return JerkSegments.from_jerks(d, j)


def test_angular_velocity_acceleration_and_jerk_match_finite_differences():
    """omega, alpha, d alpha/dt of the lean-roll composition against differences of R(t)."""
    lean, roll = wobble(40.0, 1), wobble(60.0, 2)
    T = min(lean.duration, roll.duration)
    prog = JerkSegments.from_jerks([T], [0.0])
    k = np.array([0.0, 1.0, 0.0])
    e = np.array([1.0, 0.0, 0.0])
    traj = Trajectory(np.zeros(3), np.array([1.0, 0, 0]), prog, k, e, lean=lean, roll=roll)
    h = 1e-5
    t = np.linspace(0.01, T - 0.01, 200)
    s0, sp, sm = traj.sample(t), traj.sample(t + h), traj.sample(t - h)
    # world angular velocity: [omega]_x = dR/dt R^T
    Rdot = (sp.rotation - sm.rotation) / (2 * h)
    W = Rdot @ np.transpose(s0.rotation, (0, 2, 1))
    omega_fd = np.column_stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]])
    # central difference error O(h^2 |omega'''|) ~ 1e-8; 1e-6 leaves room for rounding / h
    np.testing.assert_allclose(s0.omega, omega_fd, atol=1e-6)
    # measured 8e-9 and 6e-8 (|alpha| up to 8 rad/s^2, |d alpha/dt| up to 66 rad/s^3): 100x
    # that; a wrong or missing term (omega x omega', a sign) is of the order of the values
    np.testing.assert_allclose(s0.alpha, (sp.omega - sm.omega) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s0.angular_jerk, (sp.alpha - sm.alpha) / (2 * h), atol=1e-5)
    # quaternion and matrix agree
    w, x, y, z = s0.quaternion.T
    np.testing.assert_allclose(s0.rotation[:, 0, 1], 2 * (x * y - w * z), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(s0.quaternion, axis=1), 1.0, atol=1e-14)


@pytest.mark.parametrize("duration", [1.0, 1.2345678, 0.0004, 2.0000001])
def test_sample_times_are_1ms_apart_and_end_at_the_duration(duration):
    t = sample_times(duration)
    assert t[0] == 0.0 and t[-1] == duration
    # k ms in double precision: differences exact to ~1e-13 relative; a drifting or wrong step is off by O(1)
    np.testing.assert_allclose(np.diff(t)[:-1], 1e-3, rtol=1e-9)
    assert 0 < t[-1] - t[-2] <= 1e-3 + 1e-12


def test_csv_header_and_rows(tmp_path):
    prog = JerkSegments.from_jerks([0.1, 0.1], [10.0, -10.0])
    traj = Trajectory(np.array([1.0, 2.0, 3.0]), np.array([0, 0, 1.0]), prog, np.array([0, 1.0, 0]), np.array([1.0, 0, 0]))
    path = tmp_path / "x.csv"
    traj.to_csv(path)
    lines = path.read_text().splitlines()
    assert lines[0].split(",")[:8] == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
    assert lines[0].split(",") == CSV_COLUMNS
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert float(lines[-1].split(",")[0]) == traj.duration
    np.testing.assert_allclose(data[0, 1:4], [1, 2, 3], atol=1e-15)  # the start, written exactly
    assert len(list(tmp_path.iterdir())) == 1  # no temporary file left behind
