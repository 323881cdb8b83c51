"""The analytic planners on the regression lines: checked plans, closed-form baselines."""


import numpy as np
import pytest

from conftest import LINES, level_limits_closed_form, line_task, ruckig_duration
import toptray
from toptray import Cylinder, Limits, Status, Task, check_csv, paper_task, plan
from toptray.model import GRAVITY

ruckig = pytest.importorskip("ruckig")

# The independent check accepts |CoP|/r <= 1 + 1e-3 (the 1 kHz acceptance tolerance). The
# analytic plans are exact up to rounding (scurve) and the 2 ms acceleration grid with its
# midpoint correction (paper); 1e-6 is the tighter bound they must meet.
ANALYTIC_COP_TOL = 1e-6


@pytest.mark.parametrize("method", ["scurve", "paper"])
def test_plans_pass_the_check_on_every_line(method, any_line, tmp_path):
    task = line_task(any_line)
    res = plan(task, method)
    assert res.status is Status.FEASIBLE, res.message
    m = res.check.metrics
    assert m["max_cop_ratio"] <= 1 + ANALYTIC_COP_TOL
    assert m["max_friction_ratio"] <= 1 + ANALYTIC_COP_TOL
    assert m["min_normal_force"] > 0
    # the CSV alone (finite differences of its poses) passes too
    path = tmp_path / "plan.csv"
    res.trajectory.to_csv(path)
    rep = check_csv(path, task)
    assert rep.passed, rep.violations
    # the CSV check differentiates 1 ms poses (measured within 1e-4 of the analytic samples'
    # ratio on these lines); 1e-3 is the 1 kHz acceptance tolerance
    assert rep.metrics["max_cop_ratio"] == pytest.approx(m["max_cop_ratio"], abs=1e-3)


def test_scurve_equals_ruckig_with_the_closed_form_limits(any_line):
    task = line_task(any_line)
    a_acc, a_dec = level_limits_closed_form(task)
    ref = ruckig_duration(task.distance, task.limits.velocity, a_acc, a_dec, task.limits.jerk)
    # both exact: agreement to rounding of the peak-velocity solve (1e-9 leaves a margin)
    assert plan(task, "scurve").duration == pytest.approx(ref, rel=1e-9)


def test_paper_experiment_is_faster_than_scurve():
    task = paper_task()
    s, p = plan(task, "scurve"), plan(task, "paper")
    assert p.ok and s.ok
    assert p.duration < 0.9 * s.duration  # tilting helps by more than 10 % here (measured 14.7 %)


@pytest.mark.parametrize("name", ["paper", "horizontal", "up45_sideways", "down30", "down70_sideways"])
def test_paper_faster_where_tilting_helps(name):
    task = line_task(name)
    s, p = plan(task, "scurve"), plan(task, "paper")
    assert p.duration < s.duration


@pytest.mark.parametrize("name", sorted(LINES))
def test_paper_never_slower_than_scurve(name):
    for radius in (0.004, 0.008, 0.03):
        task = line_task(name, radius=radius)
        assert plan(task, "paper").duration <= plan(task, "scurve").duration * (1 + 1e-12)


def test_paper_lowers_the_angular_acceleration_that_would_tip_the_object():
    task = paper_task()
    body = task.body
    alpha_tip = GRAVITY * body.radius * body.mass / body.inertia_base
    assert task.limits.angular_acceleration > alpha_tip
    res = plan(task, "paper")
    for key in ("accel_alpha", "decel_alpha"):
        assert 0 < res.info[key] < alpha_tip
    assert "would tip" in res.info["note"]


def test_paper_on_a_vertical_line_is_the_scurve():
    task = line_task("vertical_up")
    assert plan(task, "paper").duration == pytest.approx(plan(task, "scurve").duration, rel=1e-12)
    assert "vertical" in plan(task, "paper").info["note"]


def test_vertical_line_is_bounded_by_lift_only():
    """Upwards, braking at more than g would throw the object off the tray."""
    task = Task(np.array([0, 0, 0.4]), Cylinder(0.008, 0.2), Limits(acceleration=30.0))
    res = plan(task, "scurve")
    assert res.info["decel_limit"] == pytest.approx((1 - task.min_normal_fraction) * GRAVITY, rel=1e-12)
    assert res.info["accel_limit"] == pytest.approx(30.0, rel=1e-12)  # the limit itself, passed through


def test_margin_makes_plans_slower_and_keeps_the_cop_inside():
    for method in ("scurve", "paper"):
        loose, tight = plan(paper_task(), method), plan(paper_task(margin=0.2), method)
        assert tight.duration > loose.duration
        assert tight.check.metrics["max_cop_ratio"] <= 0.8 * (1 + ANALYTIC_COP_TOL)


def test_paper_as_printed_overstates_the_limit_and_fails_the_check():
    """Eq. 2 read with alpha = +phi'' (the benchmarks' variant): faster than the physical paper
    plan, and its centre of pressure leaves the base (the independent check rejects it)."""
    task = paper_task()
    printed, physical = plan(task, "paper-as-printed"), plan(task, "paper")
    assert physical.ok and physical.check.passed
    assert printed.status.value == "failed" and not printed.check.passed
    assert printed.check.metrics["max_cop_ratio"] > 2.0
    assert printed.duration < physical.duration
    assert "paper-as-printed" not in toptray.METHODS
