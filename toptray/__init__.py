"""toptray: time-optimal transport of a loose, tall object standing on a robot-held tray.

Typical use::

    import toptray
    task = toptray.paper_task()                     # the seed paper's experiment
    result = toptray.plan(task)                     # method "optimal"; or "paper", "scurve"
    print(result.status, result.duration, result.check.summary())
    result.trajectory.to_csv("plan.csv")            # 1 kHz samples
    arm = toptray.plan(task, robot="panda")         # the Franka Panda's joint-space plan

Bad values are :class:`InvalidInput` naming them; every returned trajectory has passed the
independent 1 kHz check (``result.check``), or its ``status`` says why not.
"""

from .api import METHODS, plan
from .check import CheckReport, check_csv, check_samples
from .errors import Infeasible, InvalidInput, SolverFailed, ToptrayError
from .model import Cylinder, Limits, Task, paper_task
from .result import PlanResult, Status
from .trajectory import Samples, Trajectory

__all__ = [
    "METHODS",
    "CheckReport",
    "Cylinder",
    "Infeasible",
    "InvalidInput",
    "Limits",
    "PlanResult",
    "Samples",
    "SolverFailed",
    "Status",
    "Task",
    "ToptrayError",
    "Trajectory",
    "check_csv",
    "check_samples",
    "paper_task",
    "plan",
]

__version__ = "0.1.0"
