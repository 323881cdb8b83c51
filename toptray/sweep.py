r"""``toptray sweep``: many tasks through one or more planners, over a process pool, resumable.

Tasks come from a CSV (columns ``dx, dy, dz`` [m] and optionally ``radius, height, mass,
friction, margin``) or from a grid spec ``key=start:stop:n,key=value,...`` over the same keys
(``n`` points from start to stop inclusive). Every (task, method) gives one output row,
appended as soon as it is done: the task, the method, the status, the duration [s], the solve
time [s], the independent check's verdict and worst CoP ratio, and the message. Rows already in
the output file are skipped, so an interrupted sweep resumes. A task that is invalid gives a row
with status ``invalid`` and the reason; a malformed spec or file is an input error (exit 2).

A sweep of ``optimal`` plans with a variant (``variant``: ``robot`` "panda" or None,
``tray_offset`` [m], ``tilt``; the CLI's ``--robot``, ``--tray-offset``, ``--no-tilt``) writes
the columns :data:`VARIANT_COLUMNS` after the others, and they are part of a row's key. A plain
sweep writes them too into a file that has them (its rows: no robot, tilted), so the tilted and
the level plans of a task can share a file; a variant sweep is refused on a file without them
(:class:`~toptray.bench.table.ResultTable` refuses a file with other columns), whose rows could
not say which plan they are. ``compile`` (``--compile``) evaluates the same NLP as compiled
code, so the same plans: it is neither a variant nor a column, and a compiled sweep resumes a
plain one. A robot plan's line starts where the Panda's ready configuration puts the object
(the task's dx, dy, dz from there).
"""

from __future__ import annotations

import csv
import os
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from .bench.table import ResultTable, csv_header, fmt, progress
from .errors import InvalidInput

TASK_KEYS = ("dx", "dy", "dz", "radius", "height", "mass", "friction", "margin")
DEFAULTS = {"dx": 0.0, "dy": 0.0, "dz": 0.0, "radius": 0.008, "height": 0.2, "mass": None, "friction": 0.5, "margin": 0.0}
OUT_COLUMNS = [*TASK_KEYS, "method", "status", "duration", "solve_time", "check_passed", "max_cop_ratio", "message"]
#: the columns of a sweep with a variant (see the module docstring), after OUT_COLUMNS
VARIANT_COLUMNS = ["robot", "tray_offset", "tilt"]


def _number(key: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InvalidInput(f"sweep: {key} = {text!r} is not a number") from None


def parse_grid(spec: str) -> list[dict]:
    """Tasks of a grid spec ``key=start:stop:n,key=value``."""
    axes = {}
    for part in filter(None, (p.strip() for p in spec.split(","))):
        if "=" not in part:
            raise InvalidInput(f"sweep: grid entry {part!r} is not key=value or key=start:stop:n")
        key, val = (x.strip() for x in part.split("=", 1))
        if key not in TASK_KEYS:
            raise InvalidInput(f"sweep: unknown grid key {key!r} (choose from {', '.join(TASK_KEYS)})")
        bits = val.split(":")
        if len(bits) == 1:
            axes[key] = [_number(key, bits[0])]
        elif len(bits) == 3:
            n = _number(key, bits[2])
            if n != int(n) or n < 1:
                raise InvalidInput(f"sweep: {key} needs an integer number of points >= 1, got {bits[2]!r}")
            axes[key] = list(np.linspace(_number(key, bits[0]), _number(key, bits[1]), int(n)))
        else:
            raise InvalidInput(f"sweep: {key} = {val!r} is not a value or start:stop:n")
    if not axes:
        raise InvalidInput("sweep: the grid spec is empty")
    tasks = [{}]
    for key, values in axes.items():
        tasks = [{**t, key: float(v)} for t in tasks for v in values]
    return [{**DEFAULTS, **t} for t in tasks]


def read_tasks(path: str) -> list[dict]:
    """Tasks of a CSV file (see the module docstring)."""
    if not os.path.isfile(path):
        raise InvalidInput(f"sweep: task file {path!r} does not exist")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        cols = reader.fieldnames or []
        unknown = [c for c in cols if c not in TASK_KEYS]
        if unknown or not {"dx", "dy", "dz"} <= set(cols):
            raise InvalidInput(f"sweep: {path!r} needs columns dx, dy, dz (and optionally radius, height, mass, "
                               f"friction, margin); got {', '.join(cols)}")
        tasks = []
        for row in reader:
            t = dict(DEFAULTS)
            for k, v in row.items():
                if v not in (None, ""):
                    t[k] = _number(k, v)
            tasks.append(t)
    return tasks


def is_variant(variant: dict | None) -> bool:
    """Whether ``variant`` changes the plans (a robot, or the tray kept level), so that its rows
    need the VARIANT_COLUMNS to say which plan they are; ``compile`` alone does not."""
    return bool(variant) and (bool(variant.get("robot")) or not variant.get("tilt", True))


def has_variant_columns(path: str) -> bool:
    """Whether the CSV at ``path`` exists with the VARIANT_COLUMNS at its end (a variant sweep's)."""
    header = csv_header(path)
    return header is not None and header[-len(VARIANT_COLUMNS):] == VARIANT_COLUMNS


def _variant_cells(variant: dict, method: str) -> dict:
    """The VARIANT_COLUMNS cells of a variant (empty robot and tray offset for a tray-level one;
    an empty tilt for the analytic methods, which have no such option)."""
    return {"robot": variant.get("robot") or "", "tray_offset": variant.get("tray_offset"),
            "tilt": variant.get("tilt", True) if method == "optimal" else None}


def _key(task: dict, method: str, variant: dict, columns: bool) -> tuple:
    cells = _variant_cells(variant, method) if columns else {}
    return (*(fmt(task[k]) for k in TASK_KEYS), method, *(fmt(cells[k]) for k in cells))


def plan_one(task: dict, method: str, variant: dict | None = None, columns: bool = False) -> dict:
    """One output row (run in a worker process); ``variant``: the options of an optimal plan
    (see the module docstring), None for the planner's defaults; ``columns``: with the
    VARIANT_COLUMNS cells."""
    from . import plan
    from .model import Cylinder, Task

    variant = variant or {}
    row = {**task, "method": method, **(_variant_cells(variant, method) if columns else {})}
    options = {}
    if variant:
        options = {"tilt": variant.get("tilt", True)}
        if variant.get("compile"):
            options["compile"] = True
        if variant.get("robot"):
            options.update(robot=variant["robot"], tray_offset=variant["tray_offset"])
    try:
        tk = Task(np.array([task["dx"], task["dy"], task["dz"]]),
                  Cylinder(task["radius"], task["height"], task["mass"], task["friction"]), margin=task["margin"])
        res = plan(tk, method, **options)
    except InvalidInput as exc:
        return {**row, "status": "invalid", "message": str(exc)}
    m = res.check.metrics if res.check is not None else {}
    return {**row, "status": res.status.value, "duration": res.duration if res.trajectory is not None else None,
            "solve_time": res.solve_time, "check_passed": None if res.check is None else res.check.passed,
            "max_cop_ratio": m.get("max_cop_ratio"), "message": res.message}


def run_sweep(tasks: list[dict], methods, out: str, jobs: int = 1, variant: dict | None = None) -> dict:
    """Run every (task, method) not yet in ``out`` (with the optimal plans' ``variant``, if any);
    returns counts by status of the new rows."""
    variant = variant or {}
    columns = is_variant(variant) or has_variant_columns(out)
    extra = VARIANT_COLUMNS if columns else []
    table = ResultTable(out, OUT_COLUMNS + extra, [*TASK_KEYS, "method", *extra])
    done = table.done()
    todo = [(t, m) for t in tasks for m in methods if _key(t, m, variant, columns) not in done]
    total, finished = len(tasks) * len(methods), len(tasks) * len(methods) - len(todo)
    progress(finished, total, "sweep")
    counts: dict = {}
    if jobs <= 1:
        results = (plan_one(t, m, variant, columns) for t, m in todo)
        for row in results:
            table.append(row)
            counts[row["status"]] = counts.get(row["status"], 0) + 1
            finished += 1
            progress(finished, total, "sweep")
        return counts
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(plan_one, t, m, variant, columns) for t, m in todo]
        for fut in as_completed(futures):
            row = fut.result()
            table.append(row)
            counts[row["status"]] = counts.get(row["status"], 0) + 1
            finished += 1
            progress(finished, total, "sweep")
    return counts
