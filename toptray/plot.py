"""Matplotlib figure of a plan: motion profiles and every contact margin over time."""

from __future__ import annotations

import numpy as np

from .check import contact_quantities
from .model import Task
from .trajectory import atomic_write


def figure(result, task: Task):
    """A 3x3 figure of ``result``'s 1 kHz samples (independent check quantities)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    smp = result.trajectory.sample_1khz()
    t = smp.t
    u = task.direction
    body = task.body
    cq = contact_quantities(smp, task)
    fn = cq["normal_force"]
    cop = np.linalg.norm(cq["cop"], axis=1) / body.radius
    fric = np.linalg.norm(cq["tangential_force"], axis=1) / (body.friction * fn)
    tilt = np.degrees(np.arccos(np.clip(smp.rotation[:, 2, 2], -1, 1)))
    lim = task.limits

    fig, ax = plt.subplots(3, 3, figsize=(13, 9), sharex=True)
    rows = [
        (ax[0, 0], (smp.position - task.start) @ u, "progress along line [m]", None),
        (ax[0, 1], smp.velocity @ u, "velocity [m/s]", lim.velocity),
        (ax[0, 2], smp.acceleration @ u, "acceleration [m/s²]", None),
        (ax[1, 0], tilt, "tray tilt [deg]", None),
        (ax[1, 1], np.linalg.norm(smp.omega, axis=1), "|ω| [rad/s]", lim.angular_velocity),
        (ax[1, 2], smp.alpha @ task.lean_axis, "α about lean axis [rad/s²]", lim.angular_acceleration),
        (ax[2, 0], cop, "|CoP| / r", 1.0 - task.margin),
        (ax[2, 1], fric, "|F_t| / (μ F_n)", 1.0 - task.margin),
        (ax[2, 2], fn, "normal force [N]", 0.0),
    ]
    for a, y, label, limit in rows:
        a.plot(t, y, lw=1.2)
        if limit is not None:
            a.axhline(limit, color="tab:red", ls="--", lw=0.8)
            if label.startswith("α") or label.startswith("velocity"):
                a.axhline(-limit if label.startswith("α") else limit, color="tab:red", ls="--", lw=0.8)
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    for a in ax[2]:
        a.set_xlabel("t [s]")
    fig.suptitle(
        f"toptray {result.method}: {task.distance:.3g} m at {np.degrees(task.elevation):+.1f}°, "
        f"T = {result.duration:.4f} s — {body.describe()}"
    )
    fig.tight_layout()
    return fig


def plot_result(result, task: Task, path) -> None:
    """Save :func:`figure` as PNG at ``path`` (atomically)."""
    import matplotlib.pyplot as plt

    fig = figure(result, task)
    try:
        atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)
    finally:
        plt.close(fig)
