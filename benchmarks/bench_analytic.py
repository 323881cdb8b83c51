"""Planning time of the analytic planners (median over repeats), paper experiment and more lines.

    python benchmarks/bench_analytic.py [--repeats N]

Prints, per line, the median wall time per plan of ``scurve`` and ``paper`` (planner only, then
including the independent 1 kHz check) and the ratio against ``scurve`` measured in the same run.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from toptray import Cylinder, Task, plan
from toptray.api import PLANNERS
from toptray.bench.solver import median_time

LINES = {
    "paper experiment (0.5 m, +22.5 deg)": (0.5 * math.cos(math.pi / 8), 0.0, 0.5 * math.sin(math.pi / 8)),
    "horizontal 0.5 m": (0.5, 0.0, 0.0),
    "down 30 deg, 0.4 m": (0.4 * math.cos(math.radians(30)), 0.0, -0.2),
    "sideways up, 0.5 m": (0.25, 0.25, 0.35),
    "vertical up 0.4 m": (0.0, 0.0, 0.4),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args(argv)
    print(f"median over {args.repeats} repeats; python {sys.version.split()[0]}, numpy {np.__version__}")
    print(f"{'line':38s} {'scurve ms':>10s} {'paper ms':>10s} {'ratio':>7s} {'+check ms':>10s}   T_scurve  T_paper")
    for name, delta in LINES.items():
        task = Task(np.array(delta), Cylinder(0.008, 0.2))
        t_s = median_time(lambda: PLANNERS["scurve"](task), args.repeats)
        t_p = median_time(lambda: PLANNERS["paper"](task), args.repeats)
        t_pc = median_time(lambda: plan(task, "paper"), max(3, args.repeats // 3))
        T_s, T_p = plan(task, "scurve").duration, plan(task, "paper").duration
        print(f"{name:38s} {t_s * 1e3:10.3f} {t_p * 1e3:10.3f} {t_p / t_s:7.1f} {t_pc * 1e3:10.2f}   {T_s:.4f}   {T_p:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
