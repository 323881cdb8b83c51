r"""``toptray bench``: the paper's figures and ours, as resumable CSV tables and PNG figures.

Suites (each a CSV in the results folder, one row per case, appended as soon as the case is
done; a re-run skips the cases already in the file, so an interrupted run resumes):

* ``efficiency_map`` (:mod:`.efficiency`): reduction against ``scurve`` over x/z displacements
  for ``paper``, ``optimal``, ``paper-as-printed``; heatmaps ``efficiency_map_<method>.png``;
* ``robot_map`` (:mod:`.efficiency`): the same for ``optimal --robot panda`` on a coarser grid,
  with the robot plan of a level tray (``--no-tilt``) and how much shorter tilting makes it;
* ``experiment`` (:mod:`.experiment`): the paper's experiment, every planner, MuJoCo verdicts;
* ``solver`` (:mod:`.solver`): solve time and T* against mesh size, IPOPT / fatrop, warm / cold;
* ``sensitivity`` (:mod:`.sensitivity`): T against h/r, friction and each limit, what binds;
* ``steep_lines`` (:mod:`.steep`): the default plan, its start chain without the steep-line
  cold start and the cold start alone, over elevations 0-89 deg up and down.

``meta.json`` records the versions, the machine, its speed when the run started
(:func:`toptray.bench.probe.machine_probe`) and the settings of every run.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np

from .efficiency import run_efficiency_map, run_robot_map
from .experiment import run_experiment
from .sensitivity import run_sensitivity
from .solver import run_solver
from .steep import run_steep
from .table import ResultTable, fmt, progress

SUITES = {
    "efficiency_map": run_efficiency_map,
    "experiment": run_experiment,
    "sensitivity": run_sensitivity,
    "solver": run_solver,
    "steep_lines": run_steep,
    "robot_map": run_robot_map,
}

__all__ = ["SUITES", "ResultTable", "fmt", "progress", "run", "write_meta"]


def write_meta(out: str, quick: bool, suites) -> None:
    """Append this run's versions, machine and settings to ``out/meta.json``."""
    import casadi
    import pinocchio

    from .probe import machine_probe

    meta = {
        "toptray": __import__("toptray").__version__, "python": sys.version.split()[0], "numpy": np.__version__,
        "casadi": casadi.__version__, "pinocchio": pinocchio.__version__, "platform": platform.platform(),
        "machine": platform.machine(), "cpus": os.cpu_count(), "quick": quick, "suites": list(suites),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        # the machine's speed when the run started (toptray.bench.probe: the same value, the same speed)
        "machine_probe_ms": machine_probe(),
    }
    try:
        import mujoco

        meta["mujoco"] = mujoco.__version__
    except ImportError:
        meta["mujoco"] = None
    path = os.path.join(out, "meta.json")
    runs = []
    if os.path.isfile(path):
        with open(path) as f:
            runs = json.load(f).get("runs", [])
    runs.append(meta)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump({"runs": runs}, f, indent=2)
    os.replace(tmp, path)


def run(out: str, quick: bool = False, suites=None) -> dict:
    """Run the suites into ``out`` (created); returns {suite: csv path}."""
    suites = list(suites or SUITES)
    os.makedirs(out, exist_ok=True)
    write_meta(out, quick, suites)
    return {s: SUITES[s](out, quick) for s in suites}
