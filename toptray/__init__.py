"""toptray: time-optimal transport of a loose, tall object standing on a robot-held tray.

Typical use::

    import toptray
    task = toptray.paper_task()                     # the seed paper's experiment
    result = toptray.plan(task, method="paper")     # or "scurve"
    result.trajectory.to_csv("plan.csv")            # 1 kHz samples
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
