"""The Panda in the loop: robot-level plans against the tray-level optimum, and solve times.

    python benchmarks/bench_robot.py [--repeats N] [--quick]

1. Solve time of the robot-level plan of the paper's experiment (0.5 m at +22.5 deg,
   r = 8 mm, from the ready configuration): median over repeats of the NLP time (all rounds)
   and of the whole plan (tray-level warm start, IK, NLP, 1 kHz checks), with the number of
   NLP variables and iterations; the tray-level optimum's time of the same run for the ratio;
   with the stage derivatives evaluated by CasADi (``compile=False``) and compiled
   (``compile=True``; the first build compiles unless the cache has them), the two variants'
   plans made in turn, and their ratios.
2. Four lines: robot T* next to the tray-level T* of its warm start (the same mesh size, the
   middle a true cruise) and the default tray-level plan (N = 15, the middle free), how much
   slower, and the constraints that bind (1 kHz ratio to the limit >= 0.999); and the robot plan
   with the tray kept level (``tilt=False``, ``--no-tilt``) with how much shorter tilting makes
   the robot's plan.
3. Cost of one call of the NLP's Hessian and Jacobian: assembled from per-stage functions
   (evaluated by CasADi; and compiled) against CasADi's derivatives of the whole NLP graph, medians over repeats at a
   seeded random point (the evaluation of the expression graphs does not depend on the values),
   ratio in the same run.

Section 1 prints the machine probe (:mod:`toptray.bench.probe`) before and after its plans:
on the shared 2-vCPU machine the absolute times change by a factor of 2-2.5 with the
machine's speed (the compiled robot Hessian most, the probe by about 1.4).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from toptray import plan
from toptray.bench.probe import machine_probe
from toptray.bench.solver import interleaved_plans, median_time
from toptray.check import binding_constraints
from toptray.model import PAPER_DELTA, Cylinder, Task
from toptray.planners.optimal import DEFAULT_INTERIOR
from toptray.planners.robot_optimal import DEFAULT_ROBOT_N, N_CRUISE
from toptray.robot.ocp import NP, RobotOCP, get_robot_ocp
from toptray.robot.panda import DEFAULT_TRAY_OFFSET

LINES = {
    "paper (0.5 m, +22.5 deg)": PAPER_DELTA,
    "sideways 0.3 m along y": (0.0, 0.3, 0.0),
    "down-forward (0.3, 0, -0.2)": (0.3, 0.0, -0.2),
    "horizontal 0.5 m along x": (0.5, 0.0, 0.0),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one repeat, the paper line only")
    args = ap.parse_args(argv)
    reps = 1 if args.quick else args.repeats
    task = Task(np.array(PAPER_DELTA), Cylinder(0.008, 0.2))

    print(f"1. robot-level plan of the paper's experiment (median of {reps}; the NLP is built once first; "
          "the two variants' plans made in turn)")
    builds = {}
    for compile_ in (False, True):
        t0 = time.perf_counter()
        plan(task, "optimal", robot="panda", max_rounds=0, compile=compile_)  # build the NLP (not timed)
        builds[compile_] = time.perf_counter() - t0
    probe_before = machine_probe()
    timed = interleaved_plans(task, {c: dict(robot="panda", compile=c) for c in (False, True)}, reps)
    probe_after = machine_probe()
    medians = {}
    for compile_ in (False, True):
        r, t_nlp, t_total = timed[compile_]
        i = r.info
        medians[compile_] = (t_nlp, t_total)
        print(f"   derivatives {i['derivatives']:9s}: NLP {t_nlp:.2f} s, whole plan {t_total:.2f} s "
              f"(target <= 2 s, stretch <= 0.5 s); {i['n_variables']} variables, {i['n_constraints']} constraints, "
              f"{i['iterations']} iterations over {len(i['rounds'])} solves ({1e3 * t_nlp / max(i['iterations'], 1):.0f} ms "
              f"each); first plan incl. build {builds[compile_]:.0f} s")
        print(f"   T* robot {r.duration:.4f} s, tray-level {i['tray_level_duration']:.4f} s; status {r.status.value}; "
              f"kinematics: {i['kinematics_backend']}")
    (nlp_vm, whole_vm), (nlp_c, whole_c) = medians[False], medians[True]
    print(f"   compiled against CasADi's evaluation, this run: NLP {nlp_c / nlp_vm:.2f}, whole plan {whole_c / whole_vm:.2f}")
    print(f"   machine probe {probe_before:.2f} ms before, {probe_after:.2f} ms after these plans "
          "(toptray.bench.probe: the same value, the same machine speed)")

    print("\n2. robot against tray-level optimum (N = 6 both, the tray-level middle a true cruise: the warm start; "
          "default: the tray-level default plan, N = 15, middle free); level: the robot plan with the tray kept level "
          "(--no-tilt), and how much shorter tilting makes the robot plan")
    print(f"   {'line':30s} {'tray T*':>8s} {'robot T*':>9s} {'slower':>7s} {'default':>8s} {'slower':>7s} {'level':>7s} "
          f"{'tilting':>8s}  status    binds")
    for name, delta in LINES.items():
        if args.quick and not name.startswith("paper"):
            continue
        t0 = time.perf_counter()
        line = Task(np.array(delta), Cylinder(0.008, 0.2))
        r = plan(line, "optimal", robot="panda")
        dt = time.perf_counter() - t0
        if not r.ok:
            print(f"   {name:30s} {'':8s} {'':9s} {'':7s}  {r.status.value:9s} {r.message[:100]}")
            continue
        T0, Td = r.info["tray_level_duration"], plan(line, "optimal").duration
        lv = plan(line, "optimal", robot="panda", tilt=False)
        level = (f"{lv.duration:7.4f} {100 * (1 - r.duration / lv.duration):7.1f}%" if lv.ok
                 else f"{lv.status.value:>7s} {'':8s}")
        print(f"   {name:30s} {T0:8.4f} {r.duration:9.4f} {100 * (r.duration / T0 - 1):+6.1f}% {Td:8.4f} "
              f"{100 * (r.duration / Td - 1):+6.1f}% {level}  {r.status.value:9s} "
              f"{', '.join(binding_constraints(r.check.metrics, line)) or 'none'}  ({dt:.0f} s)")

    print(f"\n3. one call of the derivatives, paper experiment (median of {max(reps, 5) * 4})")
    shape = (DEFAULT_ROBOT_N, DEFAULT_INTERIOR, N_CRUISE)
    stagewise = get_robot_ocp(DEFAULT_TRAY_OFFSET, *shape, "ipopt")
    whole = RobotOCP(stagewise.robot, *shape, derivatives="auto")
    rng = np.random.default_rng(0)
    w, p, lam_g = rng.normal(size=stagewise.nw), rng.uniform(0.1, 1.0, size=NP), rng.normal(size=stagewise.ng)
    times = {}
    compiled = get_robot_ocp(DEFAULT_TRAY_OFFSET, *shape, "ipopt", "compiled")
    for name, ocp in (("CasADi, whole NLP", whole), ("stage-wise, CasADi", stagewise), ("stage-wise, compiled", compiled)):
        hess, jac = (ocp.solver.get_function(f) for f in ("nlp_hess_l", "nlp_jac_g"))
        times[name] = (median_time(lambda: hess(w, p, 1.0, lam_g), max(reps, 5) * 4),
                       median_time(lambda: jac(w, p), max(reps, 5) * 4))
    base = times["CasADi, whole NLP"]
    for name, (th, tj) in times.items():
        print(f"   {name:22s} Hessian {1e3 * th:6.1f} ms ({th / base[0]:.2f})  Jacobian {1e3 * tj:6.1f} ms ({tj / base[1]:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
