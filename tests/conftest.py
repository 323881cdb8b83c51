"""Shared fixtures: the regression lines every planner test runs on."""

import math

from toptray.model import GRAVITY

import numpy as np
import pytest

from toptray import Cylinder, Task

#: name -> displacement [m]: horizontal, inclined up/down, sideways component, vertical.
LINES = {
    "paper": (0.5 * math.cos(math.pi / 8), 0.0, 0.5 * math.sin(math.pi / 8)),
    "horizontal": (0.5, 0.0, 0.0),
    "up45_sideways": (0.25, 0.25, 0.3536),
    "down30": (0.4 * math.cos(math.radians(-30)), 0.0, 0.4 * math.sin(math.radians(-30))),
    "down70_sideways": (-0.1, 0.12, -0.43),
    "short": (0.03, 0.01, 0.0),
    "vertical_up": (0.0, 0.0, 0.4),
    "vertical_down": (0.0, 0.0, -0.4),
}


def line_task(name, radius=0.008, height=0.2, **kw):
    return Task(np.array(LINES[name]), Cylinder(radius, height), **kw)


@pytest.fixture(params=sorted(LINES))
def any_line(request):
    return request.param


def ruckig_duration(p, v, a_acc, a_dec, j):
    """Duration of ruckig's time-optimal rest-to-rest profile (the independent reference)."""
    ruckig = pytest.importorskip("ruckig")
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [p]
    inp.max_velocity, inp.max_jerk = [v], [j]
    inp.max_acceleration, inp.min_acceleration = [a_acc], [-a_dec]
    traj = ruckig.Trajectory(1)
    res = ruckig.Ruckig(1).calculate(inp, traj)
    assert res in (ruckig.Result.Working, ruckig.Result.Finished)
    return traj.duration


def level_limits_closed_form(task):
    """a_acc = g r/((h/2) cos th - r sin th), a_dec = g r/((h/2) cos th + r sin th) (physics
    note), capped by friction mu g / (cos th -+ mu sin th), lift and a_max."""
    th, r, c, mu, g = task.elevation, task.body.radius, task.body.height / 2, task.body.friction, GRAVITY
    lam = task.min_normal_fraction

    def lim(den_tip, den_fric, lift):
        cands = [task.limits.acceleration]
        if den_tip > 1e-12:
            cands.append(g * r / den_tip)
        if den_fric > 1e-12:
            cands.append(mu * g / den_fric)
        if lift is not None:
            cands.append(lift)
        return min(cands)

    s = math.sin(th)
    a_acc = lim(c * math.cos(th) - r * s, math.cos(th) - mu * s, (1 - lam) * g / -s if s < -1e-12 else None)
    a_dec = lim(c * math.cos(th) + r * s, math.cos(th) + mu * s, (1 - lam) * g / s if s > 1e-12 else None)
    return a_acc, a_dec


_PROPERTY_OUTCOMES: dict = {}
_PROPERTY_PROFILE: list = []


def pytest_runtest_logreport(report):
    """Collect the property suite's outcome counts (tests/test_properties.py) from the test
    reports, which pytest-xdist forwards from its workers."""
    if report.when != "teardown":
        return
    for name, value in report.user_properties:
        if name == "property_outcomes":
            for key, n in value.items():
                _PROPERTY_OUTCOMES[key] = _PROPERTY_OUTCOMES.get(key, 0) + n
        elif name == "property_profile" and not _PROPERTY_PROFILE:
            _PROPERTY_PROFILE.append(value)


def pytest_terminal_summary(terminalreporter):
    """The property suite's outcome breakdown: plans per test, verified / failed per method,
    and every failure with its task and reason."""
    if not _PROPERTY_OUTCOMES:
        return
    terminalreporter.section(f"property outcomes (profile {_PROPERTY_PROFILE[0] if _PROPERTY_PROFILE else '?'})")
    for key, n in sorted(_PROPERTY_OUTCOMES.items()):
        terminalreporter.write_line(f"{n:6d}  {key}")
