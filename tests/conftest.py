"""Shared fixtures: the regression lines every planner test runs on."""

import math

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
