"""Planner ``scurve``: the time-optimal S-curve along the line with a level tray (the baseline).

The tray never rotates. The line acceleration is limited to a_acc and the deceleration to a_dec
(see :func:`toptray.planar.level_limits`): the smallest of the robot's a_max, the tipping limit
of the rear edge while accelerating, a_acc <= g rho / (c cos theta - rho sin theta), and of the
front edge while decelerating, a_dec <= g rho / (c cos theta + rho sin theta) (c = h/2,
rho = (1 - F) r, theta the line's elevation; no bound where a denominator is <= 0), the friction
limits and the no-lift limit (which alone bounds a vertical line: decelerating upwards or
accelerating downwards by less than (1 - lambda) g). The profile is
:func:`toptray.scurve.rest_to_rest` with the velocity and jerk limits.
"""

from __future__ import annotations

import numpy as np

from ..errors import Infeasible
from ..model import Task
from ..planar import level_limits
from ..scurve import rest_to_rest
from ..trajectory import Trajectory


def level_tray_limits(task: Task) -> tuple[float, float]:
    a_acc, a_dec = level_limits(task)
    if not (a_acc > 0 and a_dec > 0):
        raise Infeasible(
            "the object cannot be carried on a level tray along this line at all "
            f"(admissible acceleration {a_acc:.3g}, deceleration {a_dec:.3g} m/s^2)"
        )
    return a_acc, a_dec


def trajectory_for(task: Task, progress, lean=None) -> Trajectory:
    uh = task.horizontal_direction
    roll_axis = uh if uh is not None else np.array([1.0, 0.0, 0.0])
    return Trajectory(task.start.copy(), task.direction, progress, task.lean_axis, roll_axis, lean=lean)


def plan_scurve(task: Task):
    a_acc, a_dec = level_tray_limits(task)
    lim = task.limits
    prof = rest_to_rest(task.distance, lim.velocity, a_acc, a_dec, lim.jerk)
    traj = trajectory_for(task, prof.signal())
    info = {
        "accel_limit": a_acc,
        "decel_limit": a_dec,
        "peak_velocity": prof.peak_velocity,
        "phase_times": (sum(prof.durations[:3]), prof.durations[3], sum(prof.durations[4:])),
    }
    return traj, info
