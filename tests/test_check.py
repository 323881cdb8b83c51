"""The independent check must fail plans that are not feasible."""

import re

import numpy as np
import pytest

from conftest import line_task
from toptray import Cylinder, Limits, Task, check_samples, plan
from toptray.check import samples_from_csv


def test_plan_for_a_wider_cylinder_fails_for_the_true_one():
    wide = line_task("horizontal", radius=0.012)
    true = line_task("horizontal", radius=0.008)
    res = plan(wide, "paper")
    rep = check_samples(res.trajectory.sample_1khz(), true)
    assert not rep.passed
    assert any("centre of pressure" in v for v in rep.violations)
    assert rep.metrics["max_cop_ratio"] > 1.3


def test_plan_with_high_friction_fails_with_low_friction():
    delta = np.array([0.5, 0.0, 0.0])
    planned = Task(delta, Cylinder(0.05, 0.03, friction=0.9))
    actual = Task(delta, Cylinder(0.05, 0.03, friction=0.2))
    res = plan(planned, "scurve")
    rep = check_samples(res.trajectory.sample_1khz(), actual)
    assert not rep.passed
    assert any("friction" in v for v in rep.violations)


def test_tighter_limits_are_reported():
    task = line_task("horizontal")
    res = plan(task, "scurve")
    slow = Task(task.delta, task.body, Limits(velocity=0.3))
    rep = check_samples(res.trajectory.sample_1khz(), slow)
    assert any(v.startswith("speed") for v in rep.violations)
    # the message gives the relative excess (readable where value and limit agree to 6 digits)
    (speed,) = [v for v in rep.violations if v.startswith("speed")]
    excess = rep.metrics["max_speed"] / 0.3 - 1
    assert f"by {excess:.2g} relative" in speed


def test_the_summary_shows_the_first_violations_and_counts_the_others():
    """A plan checked against limits ten times tighter breaks every kinematic limit (and the
    contact, for a narrower object): the one-line summary names three, counts the others."""
    task = line_task("horizontal")
    res = plan(task, "paper")
    tight = Task(task.delta, Cylinder(0.002, 0.3), Limits(velocity=0.06, acceleration=1.3, jerk=650.0,
                                                           angular_velocity=0.26, angular_acceleration=0.9,
                                                           angular_jerk=600.0))
    rep = check_samples(res.trajectory.sample_1khz(), tight)
    assert len(rep.violations) >= 5
    text = rep.summary()
    assert text == "failed: " + "; ".join(rep.violations[:3]) + f"; and {len(rep.violations) - 3} more"
    assert rep.summary(shown=len(rep.violations)) == "failed: " + "; ".join(rep.violations)


def test_wrong_target_and_nan_are_reported():
    task = line_task("horizontal")
    res = plan(task, "scurve")
    other = Task(np.array([0.6, 0.0, 0.0]), task.body)
    assert any("ends" in v for v in check_samples(res.trajectory.sample_1khz(), other).violations)
    smp = res.trajectory.sample_1khz()
    smp.acceleration[10, 0] = np.nan
    assert not check_samples(smp, task).passed


def test_csv_finite_differences_reproduce_the_analytic_samples(tmp_path):
    """The CSV check sees what the planner sampled, to finite-difference accuracy."""
    task = line_task("paper")
    res = plan(task, "paper")
    path = tmp_path / "p.csv"
    res.trajectory.to_csv(path)
    fd = samples_from_csv(path)
    an = res.trajectory.sample_1khz()
    # positions are written with 15 significant digits (values below 1 m): round-off only
    np.testing.assert_allclose(fd.position, an.position, atol=1e-12)
    # central differences of a piecewise cubic at 1 ms: error <= j dt^2 / 6 ~ 1e-3 m/s
    assert np.max(np.abs(fd.velocity - an.velocity)) < 2e-3
    inner = slice(5, -5)
    assert np.median(np.abs(fd.acceleration[inner] - an.acceleration[inner])) < 1e-2
    assert np.median(np.abs(fd.omega[inner] - an.omega[inner])) < 1e-3


def test_check_csv_from_python_names_a_bad_file(tmp_path):
    """check_csv called from Python: a missing file, an empty one, one without the trajectory
    columns and a binary one are InvalidInput naming the file and the reason (the CLI says the
    same), not an OSError or a KeyError."""
    import pathlib

    from toptray import InvalidInput, check_csv, paper_task

    empty, other, binary = tmp_path / "empty.csv", tmp_path / "other.csv", tmp_path / "binary.csv"
    empty.write_text("")
    other.write_text("a,b\n1,2\n3,4\n")
    binary.write_bytes(b"\xff\xfe\x00 not text")
    cases = [(pathlib.Path(tmp_path / "missing.csv"), "does not exist"), (str(tmp_path), "does not exist"),
             (None, "does not exist"), (empty, "empty file"), (other, "no column t, x, y, z, qw, qx, qy, qz"),
             (binary, "codec can't decode")]
    for path, why in cases:
        with pytest.raises(InvalidInput, match="FILE.csv .*" + re.escape(why)):
            check_csv(path, paper_task())


def test_the_check_measures_how_far_a_plan_leaves_the_segment_along_the_line():
    """Samples that back up 2 mm behind the start (a half sine over 0.2 s, its peak on the
    sample at t = 0.1 s), cross the 0.4 m line along x, and overshoot its end by 3 mm the same
    way: the metrics are those two distances, and neither is a violation of its own (the task
    is the line, not the segment)."""
    import numpy as np

    from toptray.check import check_samples
    from toptray.model import Cylinder, Task
    from toptray.trajectory import Samples

    t = np.linspace(0.0, 1.0, 1001)
    d = 0.4
    x = np.interp(t, [0.2, 0.8], [0.0, d])
    x[t < 0.2] = -0.002 * np.sin(np.pi * t[t < 0.2] / 0.2)
    x[t > 0.8] = d + 0.003 * np.sin(np.pi * (t[t > 0.8] - 0.8) / 0.2)
    n = t.size
    zero = np.zeros((n, 3))
    smp = Samples(t, np.column_stack([x, np.zeros(n), np.zeros(n)]), zero, zero, zero,
                  np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), zero, zero, zero)
    report = check_samples(smp, Task(np.array([d, 0.0, 0.0]), Cylinder(0.008, 0.2)))
    assert report.metrics["max_behind_start"] == pytest.approx(0.002, abs=1e-15)
    assert report.metrics["max_past_end"] == pytest.approx(0.003, abs=1e-15)
    assert not any("behind" in v or "past" in v for v in report.violations)
