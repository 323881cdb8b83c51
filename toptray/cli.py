"""Command line: ``toptray plan`` (and ``toptray check``).

Exit codes: 0 success; 2 invalid input (one line naming the bad value); 3 no feasible plan
or a plan that failed the independent check (one line saying why). Output files are written
only for plans that passed the check, atomically (temporary file, then rename).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from .bench import SUITES as BENCH_SUITES
from .errors import InvalidInput, ToptrayError
from .model import DEFAULT_FRICTION, PAPER_DELTA, Cylinder, Limits, Task

EXIT_OK, EXIT_INVALID, EXIT_INFEASIBLE = 0, 2, 3

DEFAULT_METHOD = "optimal"

DESCRIPTION = """\
Plan the fastest rest-to-rest transport of a cylinder standing loose on a robot-held tray
along a straight line, so that it neither tips, slides nor lifts. Without options this plans
the seed paper's experiment: 0.5 m at pi/8 upwards in the x-z plane, an aluminium cylinder
r = 8 mm, h = 0.2 m, and the paper's limits. Every plan is checked independently on its 1 kHz
samples before anything is printed as a result or written to a file.
"""

EPILOG = """\
methods:
  scurve   level tray, time-optimal jerk-limited S-curve (the paper's baseline)
  paper    the paper's planner: the tray leans with an S-curve, the translation follows the
           centre-of-pressure balance (Eq. 2, physically correct sign)
  optimal  time-optimal plan: CasADi direct collocation (IPOPT or fatrop), warm-started from
           the paper plan, checked and if needed tightened at 1 kHz (default)

examples:
  toptray plan                                   # the paper's experiment, readable summary
  toptray plan --method scurve --json            # one JSON object on stdout
  toptray plan --delta 0.3 0.2 -0.1 --radius 0.01 --height 0.15 --out plan.csv --plot plan.png
  toptray check plan.csv --delta 0.3 0.2 -0.1 --radius 0.01 --height 0.15
  toptray plan --robot panda --out robot.csv       # the Panda's joint motion (q1..q7, tau1..tau7 in the CSV)
  toptray check robot.csv --robot panda            # Cartesian and joint checks of a robot plan

units: metres, seconds, kilograms, radians. Exit codes: 0 ok, 2 invalid input, 3 no feasible plan.
"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of usage dumps."""

    def error(self, message):  # noqa: D401
        raise InvalidInput(message)


def _add_task_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("task")
    g.add_argument("--delta", nargs=3, type=float, metavar=("DX", "DY", "DZ"), default=list(PAPER_DELTA),
                   help="displacement of the object's base centre, world frame, z up [m] (default: 0.5 m at pi/8 up in x-z)")
    g.add_argument("--start", nargs=3, type=float, metavar=("X", "Y", "Z"), default=None,
                   help="start point of the base centre [m] (default: origin; with --robot: R at --start-q)")
    g.add_argument("--radius", type=float, default=0.008, metavar="R", help="cylinder base radius [m] (default 0.008)")
    g.add_argument("--height", type=float, default=0.2, metavar="H", help="cylinder height [m] (default 0.2)")
    g.add_argument("--mass", type=float, default=None, metavar="M", help="cylinder mass [kg] (default: aluminium, 2700 kg/m^3)")
    g.add_argument("--friction", type=float, default=DEFAULT_FRICTION, metavar="MU",
                   help=f"friction coefficient object/tray (default {DEFAULT_FRICTION})")
    g.add_argument("--margin", type=float, default=0.0, metavar="F",
                   help="safety margin in [0, 1): CoP within (1-F) r, friction within (1-F) mu (default 0)")
    lim = Limits()
    g = p.add_argument_group("limits (defaults: the paper's)")
    for flag, attr, unit in (
        ("--max-velocity", "velocity", "m/s"),
        ("--max-acceleration", "acceleration", "m/s^2"),
        ("--max-jerk", "jerk", "m/s^3"),
        ("--max-angular-velocity", "angular_velocity", "rad/s"),
        ("--max-angular-acceleration", "angular_acceleration", "rad/s^2"),
        ("--max-angular-jerk", "angular_jerk", "rad/s^3"),
    ):
        g.add_argument(flag, type=float, default=getattr(lim, attr), dest=attr, metavar="X",
                       help=f"[{unit}] (default {getattr(lim, attr):g})")


def _task_from(args) -> Task:
    limits = Limits(
        velocity=args.velocity,
        acceleration=args.acceleration,
        jerk=args.jerk,
        angular_velocity=args.angular_velocity,
        angular_acceleration=args.angular_acceleration,
        angular_jerk=args.angular_jerk,
    )
    body = Cylinder(args.radius, args.height, args.mass, args.friction)
    start = args.start if args.start is not None else [0.0, 0.0, 0.0]
    return Task(np.array(args.delta), body, limits, np.array(start), args.margin)


def _add_robot_file_arguments(p: argparse.ArgumentParser, robot_help: str) -> None:
    """--robot and --tray-offset of the commands that read a robot plan's CSV."""
    p.add_argument("--robot", choices=["panda"], default=None, help=robot_help)
    p.add_argument("--tray-offset", type=float, default=0.05, metavar="D", dest="tray_offset",
                   help="tray offset above the flange [m] of the plan (default 0.05)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="toptray", description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    pp = sub.add_parser("plan", help="plan a transport (see toptray plan --help)", description=DESCRIPTION, epilog=EPILOG,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_task_arguments(pp)
    g = pp.add_argument_group("planner and output")
    g.add_argument("--method", choices=["scurve", "paper", "optimal"], default=DEFAULT_METHOD,
                   help=f"planner (default {DEFAULT_METHOD})")
    g.add_argument("--out", metavar="FILE.csv", help="write the 1 kHz trajectory as CSV (t,x,y,z,qw,qx,qy,qz,...)")
    g.add_argument("--plot", metavar="FILE.png", help="plot the profiles and contact margins")
    g.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of the summary")
    g.add_argument("--verify", action="store_true",
                   help="replay the plan in MuJoCo before writing anything; its verdict goes into the output "
                   "(exit 3 and no files unless upright)")
    g = pp.add_argument_group("optimal method")
    g.add_argument("--no-tilt", action="store_true", help="keep the tray level (the optimum is then the exact S-curve; with --robot the arm keeps "
                   "it level: the robot's baseline without tray rotation)")
    g.add_argument("--true-cruise", action="store_true", dest="true_cruise",
                   help="keep the middle interval a true cruise (zero acceleration and tilt rates at its start, zero "
                        "jerk): skips the re-solve with it free, which about doubles the iterations and shortens plans by "
                        "0.6 %% on average, up to about 5 %% on short lines")
    g.add_argument("--solver", choices=["ipopt", "fatrop"], default="ipopt", help="NLP solver (default ipopt)")
    g.add_argument("--linear-solver", choices=["auto", "mumps", "ldl"], default="auto", dest="linear_solver",
                   help="IPOPT's linear solver for the tray-level NLP: ldl, toptray's sparse LDL^T compiled with the "
                        "system's C compiler (once, under a second, into the cache), or mumps; auto (default): ldl "
                        "where a C compiler works, else mumps")
    g.add_argument("--warm-start", choices=["paper", "scurve", "cold"], default="paper", dest="warm_start",
                   help="initial guess (default paper; cold: a straight-line guess, for comparison)")
    g.add_argument("--mesh", type=int, default=None, metavar="N",
                   help="intervals per acceleration / deceleration phase (default 15, refined to 30 if its optimum is "
                        "slower than an analytic plan; 6 with --robot); a mesh given is never refined")
    g.add_argument("--time-limit", type=float, default=None, metavar="S", dest="time_limit",
                   help="wall-clock budget of the plan [s]: no new solve starts after it, and a running solve "
                        "is stopped at it (default 60; 600 with --robot)")
    g.add_argument("--compile", action="store_true",
                   help="evaluate the NLP's stage functions as compiled C (needs a C compiler; compiled once into "
                   "$TOPTRAY_CACHE or ~/.cache/toptray: about 2.5 s for the tray-level NLP, about 40 s for the robot's "
                   "per tray offset, any object; without --compile the tray-level NLP's are compiled where a C "
                   "compiler works, and the robot NLP's used if already there: the same plan, bit for bit)")
    g = pp.add_argument_group("robot (with --method optimal)")
    g.add_argument("--robot", choices=["panda"], default=None,
                   help="plan the joint motion of a Franka Panda holding the tray (exports q1..q7, tau1..tau7 too)")
    g.add_argument("--start-q", nargs=7, type=float, default=None, metavar="Q", dest="start_q",
                   help="start configuration [rad], the tray level (default: the ready configuration with the tray level)")
    g.add_argument("--tray-offset", type=float, default=None, metavar="D", dest="tray_offset",
                   help="distance of the object's base centre above the flange along its axis [m] (default 0.05)")

    pc = sub.add_parser("check", help="check a trajectory CSV independently (finite differences of its poses)",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        description="Rebuild velocities and accelerations of FILE.csv from its positions and quaternions "
                        "and check every contact condition and limit for the given task.")
    pc.add_argument("file", metavar="FILE.csv")
    _add_task_arguments(pc)
    pb = sub.add_parser("bench", help="run the benchmark suites into a results folder (resumable)",
                        description="Run the benchmark suites (efficiency map, robot map, the paper's experiment, solver, "
                        "sensitivity) and write CSV tables, PNG figures and meta.json into --out. Cases already in "
                        "the tables are skipped, so an interrupted run resumes.")
    pb.add_argument("--quick", action="store_true", help="small grids (CI: under two minutes)")
    pb.add_argument("--out", default="results", metavar="DIR", help="results folder (default: results)")
    pb.add_argument("--suite", action="append", choices=list(BENCH_SUITES), default=None,
                    help="run only this suite (repeatable; default: all)")
    ps = sub.add_parser("sweep", help="plan many tasks (CSV or grid spec) over a process pool, resumable",
                        description="Plan every task of --tasks FILE.csv (columns dx,dy,dz[,radius,height,mass,friction,"
                        "margin]) or of --grid 'dx=0.1:0.5:5,dz=-0.2:0.2:3,radius=0.008' with every --method; one row per "
                        "(task, method) appended to --out as it finishes; rows already there are skipped.")
    src = ps.add_mutually_exclusive_group(required=True)
    src.add_argument("--tasks", metavar="FILE.csv", help="task table")
    src.add_argument("--grid", metavar="SPEC", help="grid spec key=start:stop:n,key=value,...")
    ps.add_argument("--method", action="append", choices=["scurve", "paper", "optimal"], default=None,
                    help="planner (repeatable; default optimal)")
    ps.add_argument("--out", required=True, metavar="FILE.csv", help="output table (appended; resumable)")
    ps.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N", help="worker processes (default: all cores)")
    g = ps.add_argument_group("optimal plans (with --method optimal only); a sweep with any of these writes the "
                              "columns robot, tray_offset, tilt after the others (and only such sweeps resume its file)")
    g.add_argument("--no-tilt", action="store_true", help="keep the tray level (as toptray plan --no-tilt)")
    g.add_argument("--robot", choices=["panda"], default=None,
                   help="plan the Panda's joint motion from its ready configuration (as toptray plan --robot panda)")
    g.add_argument("--tray-offset", type=float, default=None, metavar="D", dest="tray_offset",
                   help="with --robot: the object's base centre above the flange [m] (default 0.05)")
    g.add_argument("--compile", action="store_true", help="evaluate the NLP's stage functions as compiled C (as toptray plan)")
    pv = sub.add_parser("verify", help="replay a trajectory CSV in MuJoCo with the object as a free body",
                        description="Replay FILE.csv's tray motion in MuJoCo (tray driven through joints, the cylinder free "
                        "on it) and report its largest tilt relative to the tray, slip and lift, and a verdict: upright, "
                        "tipped, slid or lifted. Exit 0 when upright, 3 otherwise. Needs mujoco (pip install 'toptray[sim]').")
    pv.add_argument("file", metavar="FILE.csv")
    pv.add_argument("--radius", type=float, required=True, metavar="R", help="cylinder base radius [m]")
    pv.add_argument("--height", type=float, required=True, metavar="H", help="cylinder height [m]")
    pv.add_argument("--mass", type=float, default=None, metavar="M", help="cylinder mass [kg] (default: aluminium)")
    pv.add_argument("--friction", type=float, default=DEFAULT_FRICTION, metavar="MU",
                    help=f"friction coefficient object/tray (default {DEFAULT_FRICTION})")
    pv.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    _add_robot_file_arguments(pv, "replay the joint columns q1..q7 with the Panda's kinematics (position-driven "
                              "joints, the tray on the flange) instead of the Cartesian pose columns")
    pc.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    _add_robot_file_arguments(pc, "also check the joint columns q1..q7 against the Panda's limits (torques by numeric "
                              "pinocchio.rnea); the line starts at the CSV's first position")
    return p


def _check_writable(flag: str, path: str | None) -> None:
    if path is None:
        return
    directory = os.path.dirname(os.path.abspath(path)) or "."
    if not os.path.isdir(directory):
        raise InvalidInput(f"{flag} {path!r}: directory {directory!r} does not exist")
    if os.path.isdir(path):
        raise InvalidInput(f"{flag} {path!r} is a directory")
    if not os.access(directory, os.W_OK):
        raise InvalidInput(f"{flag} {path!r}: directory {directory!r} is not writable")


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


#: the summary's line under a robot plan whose NLP CasADi evaluated (no compiled libraries in the
#: cache): on the paper's experiment the compiled NLP took 1.31 instead of 4.35 s (bench_robot.py,
#: 2026-12-23), and compiling took about 20 s once
COMPILE_HINT = ("the robot NLP's derivatives were evaluated by CasADi; --compile (once: it compiles them into the "
                "cache, 20-70 s) makes its NLP about 3 times faster, and later plans use the cache without it")


def _summary(task: Task, result, baselines, n_samples: int) -> str:
    m = result.check.metrics
    d = task.delta
    lines = [
        f"toptray plan — method {result.method}",
        f"  line      delta = ({d[0]:.4g}, {d[1]:.4g}, {d[2]:.4g}) m: {task.distance:.4g} m at "
        f"{math.degrees(task.elevation):+.1f} deg elevation",
        f"  object    {task.body.describe()}" + (f", margin {task.margin:g}" if task.margin else ""),
        f"  duration  {result.duration:.4f} s   (planned in {result.solve_time * 1e3:.1f} ms)",
    ]
    for baseline in baselines:
        if baseline.ok:
            red = 100.0 * (1.0 - result.duration / baseline.duration)
            lines.append(f"  baseline  {baseline.method:6s} {baseline.duration:.4f} s -> {red:.1f} % shorter")
    if "iterations" in result.info:
        i = result.info
        lines.append(
            f"  solver    {i['solver']} {i['return_status']}, {i['iterations']} iterations, {i['n_variables']} variables, "
            f"{len(i['rounds'])} solve(s)" + (f", linear solver {i['linear_solver']}" if i.get("linear_solver") else "")
            + f"; planned with margin {i['planning_margin']:.2e}"
        )
        mid = i.get("middle")
        if mid and "true_cruise_duration" in mid:
            T0 = mid["true_cruise_duration"]
            how = (f"free ({mid['intervals']} intervals): {100 * (result.duration / T0 - 1):+.2f} % against the true cruise"
                   if mid["free"] else f"a true cruise; {mid.get('note', '')}")
            lines.append(f"  middle    {how} ({T0:.4f} s)")
    if "robot" in result.info:
        i = result.info
        T0 = i["tray_level_duration"]
        level = not i.get("tilt", True)
        # (a tilting plan whose solves all failed: the level robot optimum, LEVEL_START)
        kept_level = level or i.get("level_fallback", False)
        lines.append(
            f"  robot     Panda from q0 = {np.round(i['start_q'], 3).tolist()}, R starts at {np.round(i['start'], 3).tolist()} m"
            + ("; the tray kept level" if kept_level else "")
            + (" (no tilting solve converged)" if kept_level and not level else "")
            + (f" (its NLP's rows in the form {i['level_rows']!r}, toptray.robot.ocp.LEVEL_ROWS)"
               if kept_level and i.get("level_rows") not in (None, "node equalities") else "")
            + f"; {'level ' if level else ''}tray-level optimum of the "
            f"warm start (its mesh, the middle a true cruise) {T0:.4f} s (robot {100 * (result.duration / T0 - 1):+.1f} %)"
        )
        lines.append(
            "  joints    max |dq|/limit {:.3f}, |ddq| {:.3f}, |tau| {:.3f}, |dtau/dt| {:.3f}; closest to a position limit {:.3f} rad".format(
                m["max_joint_velocity_ratio_all"], m["max_joint_acceleration_ratio_all"], m["max_joint_torque_ratio_all"],
                m["max_joint_torque_rate_ratio_all"], m["min_joint_limit_distance"])
        )
        if i.get("derivatives") == "stagewise":
            lines.append(f"  hint      {COMPILE_HINT}")
    lines.append(
        f"  motion    peak speed {m['max_speed']:.3g} m/s, peak acceleration {m['max_acceleration']:.3g} m/s^2, "
        f"max tilt {m['max_tilt_deg']:.2f} deg; along the line {1e3 * m['max_behind_start']:.2f} mm behind the start, "
        f"{1e3 * m['max_past_end']:.2f} mm past the end at most"
    )
    note = result.info.get("note")
    if note:
        lines.append(f"  note      {note}")
    lines.append(
        f"  check     {result.check.summary()} on {n_samples} samples at 1 kHz: "
        f"max |CoP|/r {m['max_cop_ratio']:.6f}, min normal force {m['min_normal_force']:.4g} N, "
        f"max friction ratio {m['max_friction_ratio']:.4f}"
    )
    return "\n".join(lines)


def _cmd_plan(args) -> int:
    from .api import plan

    task = _task_from(args)
    _check_writable("--out", args.out)
    _check_writable("--plot", args.plot)
    options = {}
    if args.robot is None and (args.start_q is not None or args.tray_offset is not None):
        raise InvalidInput("--start-q and --tray-offset apply to --robot panda")
    if args.robot is not None:
        if args.method != "optimal":
            raise InvalidInput(f"--robot needs --method optimal, not {args.method!r}")
        if args.start is not None:
            raise InvalidInput("--start does not apply to --robot (the line starts where --start-q puts the tray)")
        if args.true_cruise:
            raise InvalidInput("--true-cruise applies to tray-level plans: the middle intervals of a --robot plan "
                               "are always free")
        if args.linear_solver != "auto":
            raise InvalidInput(f"--linear-solver {args.linear_solver} applies to tray-level plans, not to --robot")
    if args.method == "optimal":
        options = {"solver": args.solver, "warm_start": args.warm_start, "tilt": not args.no_tilt}
        if args.true_cruise:
            options["free_middle"] = False
        if args.linear_solver != "auto":
            options["linear_solver"] = args.linear_solver
        if args.mesh is not None:
            if args.mesh < 2:
                raise InvalidInput(f"--mesh must be an integer >= 2, got {args.mesh}")
            options["N"] = args.mesh
            if args.robot is None:
                options["refine"] = False  # the mesh the user asked for, not a finer one
        if args.time_limit is not None:
            if not (math.isfinite(args.time_limit) and args.time_limit > 0):
                raise InvalidInput(f"--time-limit must be a positive number of seconds, got {args.time_limit}")
            options["time_limit"] = args.time_limit
        if args.robot is not None:
            options.update(robot=args.robot, start_q=args.start_q)
            if args.tray_offset is not None:
                options["tray_offset"] = args.tray_offset
        if args.compile:
            options["compile"] = True
    elif (args.no_tilt or args.true_cruise or args.mesh is not None or args.solver != "ipopt"
          or args.warm_start != "paper" or args.time_limit is not None or args.compile or args.linear_solver != "auto"):
        raise InvalidInput(f"--no-tilt, --true-cruise, --solver, --warm-start, --mesh, --time-limit, --compile and "
                           f"--linear-solver apply to --method optimal, not {args.method!r}")
    result = plan(task, args.method, **options)
    if not result.ok:
        if args.json:
            print(json.dumps(_json_safe(result.summary_dict())))
        print(f"toptray: no feasible plan ({result.status.value}): {result.message}", file=sys.stderr)
        return EXIT_INFEASIBLE
    if args.robot is not None:  # the line starts where --start-q puts the tray: the plot and summary need that start
        task = task.replace(start=np.array(result.info["start"]))
    samples = result.samples if result.samples is not None else result.trajectory.sample_1khz()
    if args.verify:
        rep = _replay(samples, task.body)
        result.info["verify"] = rep.as_dict()
        if args.robot is not None and rep.upright:  # the joint replay must agree
            rep = _replay(samples, task.body, result.trajectory.robot)
            result.info["verify"] = {**rep.as_dict(), "cartesian": result.info["verify"]}
        if not rep.upright:
            if args.json:
                print(json.dumps(_json_safe({**result.summary_dict(), "verify": rep.as_dict()})))
            print(f"toptray: the plan passed the check but the object {rep.verdict} in the MuJoCo replay "
                  f"(max tilt {rep.max_tilt_deg:.2f} deg, slip {rep.max_slip * 1e3:.2f} mm)", file=sys.stderr)
            return EXIT_INFEASIBLE
    _write_outputs(args, result, task, samples)
    if args.json:
        out = result.summary_dict()
        if args.verify:
            out["verify"] = result.info["verify"]
        print(json.dumps(_json_safe(out)))
    else:
        baselines = [plan(task, m) for m in ("scurve", "paper") if m != args.method]
        print(_summary(task, result, baselines, samples.t.size))
    return EXIT_OK


def _write_outputs(args, result, task: Task, samples) -> None:
    """--out then --plot, each atomically; if a later one fails, the earlier ones of this
    command are removed again, so a failed command leaves no result behind."""
    written = []
    try:
        if args.out:
            result.trajectory.to_csv(args.out, samples)
            written.append(args.out)
        if args.plot:
            from .plot import plot_result

            plot_result(result, task, args.plot)
            written.append(args.plot)
    except BaseException:
        for path in written:
            try:
                os.unlink(path)
            except OSError:
                pass
        raise


def _check_robot_csv(args, task: Task):
    from .check import CheckReport, check_csv, columns, read_csv
    from .planners.robot_optimal import LINE_TOL
    from .robot.check import check_joint_samples
    from .robot.panda import load_panda

    cols = read_csv(args.file)
    q = np.column_stack(columns(cols, [f"q{j}" for j in range(1, 8)], args.file))
    start = np.array([c[0] for c in columns(cols, ("x", "y", "z"), args.file)])
    if args.start is not None and np.linalg.norm(start - np.array(args.start)) > LINE_TOL:
        raise InvalidInput(f"--start {args.start} is not where FILE.csv starts ({np.round(start, 6).tolist()})")
    task = task.replace(start=start)
    cart = check_csv(args.file, task, position_tol=LINE_TOL)
    joints = check_joint_samples(load_panda(task.body, args.tray_offset), cols["t"], q)
    return CheckReport(cart.passed and joints.passed, {**cart.metrics, **joints.metrics}, cart.violations + joints.violations)


def _replay(samples, body, robot=None):
    """MuJoCo replay of the Cartesian samples, or (``robot`` given) of the joint samples."""
    try:
        from .sim.mujoco_replay import MujocoMissing, replay_joints, replay_samples
        if robot is None:
            return replay_samples(samples, body)
        return replay_joints(samples.t, samples.q, robot, body.radius, body.height, body.mass, body.friction)
    except MujocoMissing as exc:
        raise InvalidInput(str(exc)) from None


def _cmd_sweep(args) -> int:
    from .sweep import parse_grid, read_tasks, run_sweep

    if args.jobs < 1:
        raise InvalidInput(f"--jobs must be >= 1, got {args.jobs}")
    methods = args.method or ["optimal"]
    if args.tray_offset is not None and args.robot is None:
        raise InvalidInput("--tray-offset applies to --robot panda")
    variant = {}
    if args.robot is not None or args.no_tilt or args.compile:
        other = [m for m in methods if m != "optimal"]
        if other:
            raise InvalidInput(f"--robot, --no-tilt and --compile apply to --method optimal, not {other[0]!r}")
        variant = {"robot": args.robot, "tilt": not args.no_tilt, "compile": args.compile}
        if args.robot is not None:
            from .options import real_in
            from .robot.panda import DEFAULT_TRAY_OFFSET

            offset = DEFAULT_TRAY_OFFSET if args.tray_offset is None else args.tray_offset
            variant["tray_offset"] = real_in("tray offset", offset, 0.0, 0.5, "m")
    tasks = read_tasks(args.tasks) if args.tasks else parse_grid(args.grid)
    _check_writable("--out", args.out)
    counts = run_sweep(tasks, methods, args.out, args.jobs, variant)
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "nothing new"
    print(f"{args.out}: {summary}")
    return EXIT_OK


def _cmd_verify(args) -> int:
    from .check import not_a_trajectory, samples_from_csv

    body = Cylinder(args.radius, args.height, args.mass, args.friction)
    try:
        smp = samples_from_csv(args.file)
        robot = None
        if args.robot is not None:
            from .check import columns, read_csv
            from .robot.panda import load_panda

            smp.q = np.column_stack(columns(read_csv(args.file), [f"q{j}" for j in range(1, 8)], args.file))
            robot = load_panda(body, args.tray_offset)
    except InvalidInput:
        raise
    except (ValueError, KeyError, IndexError, StopIteration) as exc:
        raise not_a_trajectory(args.file, exc) from None
    rep = _replay(smp, body, robot)
    if args.json:
        print(json.dumps(_json_safe(rep.as_dict())))
    else:
        print(f"{args.file}: {rep.verdict} in MuJoCo (max tilt {rep.max_tilt_deg:.2f} deg relative to the tray, "
              f"slip {rep.max_slip * 1e3:.2f} mm, lift {rep.max_lift * 1e3:.2f} mm)")
    return EXIT_OK if rep.upright else EXIT_INFEASIBLE


def _cmd_check(args) -> int:
    from .check import check_csv, not_a_trajectory

    task = _task_from(args)
    try:
        if args.robot is None:
            report = check_csv(args.file, task)
        else:
            report = _check_robot_csv(args, task)
    except InvalidInput:
        raise
    except (ValueError, KeyError, IndexError, StopIteration) as exc:
        raise not_a_trajectory(args.file, exc) from None
    if args.json:
        print(json.dumps(_json_safe({"passed": report.passed, "violations": report.violations, **report.metrics})))
    else:
        print(f"{args.file}: {report.summary()}; max |CoP|/r {report.metrics.get('max_cop_ratio', float('nan')):.6f}")
    return EXIT_OK if report.passed else EXIT_INFEASIBLE


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command == "plan":
            return _cmd_plan(args)
        if args.command == "verify":
            return _cmd_verify(args)
        if args.command == "sweep":
            return _cmd_sweep(args)
        if args.command == "bench":
            from .bench import run

            for suite, path in run(args.out, args.quick, args.suite).items():
                print(f"{suite}: {path}")
            return EXIT_OK
        return _cmd_check(args)
    except InvalidInput as exc:
        print(f"toptray: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except ToptrayError as exc:
        print(f"toptray: {exc}", file=sys.stderr)
        return EXIT_INFEASIBLE
    except OSError as exc:
        print(f"toptray: error: cannot write output: {exc}", file=sys.stderr)
        return EXIT_INVALID


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
