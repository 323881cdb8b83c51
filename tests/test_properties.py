"""Property tests over the whole input space (hypothesis, fixed seed).

Random tasks over wide ranges — line directions including vertical and steeply downwards,
distances 1 mm - 2 m, radii 1 - 50 mm, heights 1 cm - 0.5 m, friction 0.05 - 2, every limit
scaled over two orders of magnitude, margins 0 - 0.5 — go through every method. Each must
return a plan that passes the independent 1 kHz check, or a typed failure with a reason;
never a plan that fails the check presented as a result, never an unhandled exception.

Profiles (``TOPTRAY_PROPERTY_PROFILE``): ``ci`` (default, a few minutes on 2 cores) and
``release`` (ten times the examples). ``derandomize=True`` fixes the seed: two runs of the same
code draw the same cases, but a change elsewhere can change the later ones even where it changes
no plan (measured: test_more_friction_never_slower[optimal], release profile, before and after
a planner change that left these plans identical: the same first 6 examples, then different
ones). The falsifying example Hypothesis prints shows numpy arrays to 8 digits only, so every
task a failing example planned is also printed as an exact Python expression
(:func:`reproducer`, through ``hypothesis.note``) that plans it again. The outcome counts are
printed at the end of the pytest run.
"""

from __future__ import annotations

import collections
import math
import os
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, note, settings
from hypothesis import strategies as st

from toptray import Cylinder, Limits, Status, Task, plan
from toptray.planners.optimal import NEVER_SLOWER_TOL

PROFILE = os.environ.get("TOPTRAY_PROPERTY_PROFILE", "ci")
SCALE = {"ci": 1, "release": 10}[PROFILE]


#: TOPTRAY_PROPERTY_NO_SHRINK=1 reports the first failing example as found (shrinking re-plans
#: many variants, minutes each when the optimizer is involved)
PHASES = (None if not os.environ.get("TOPTRAY_PROPERTY_NO_SHRINK")
          else (Phase.explicit, Phase.reuse, Phase.generate))


def examples(n: int):
    return settings(max_examples=n * SCALE, deadline=None, derandomize=True, database=None, phases=PHASES or tuple(Phase),
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


#: a plan slower than this [s] is listed in the outcome table with its task
SLOW_PLAN = 20.0

#: outcome counts "<method>: verified" / "<method>: <status>: <reason>", printed by conftest
OUTCOMES: collections.Counter = collections.Counter()


@pytest.fixture(autouse=True)
def _report_outcomes(request):
    """Attach this test's outcome counts to its report; conftest sums them (also across
    pytest-xdist workers) and prints the table at the end of the run."""
    before = collections.Counter(OUTCOMES)
    yield
    request.node.user_properties.append(("property_outcomes", dict(OUTCOMES - before)))
    request.node.user_properties.append(("property_profile", PROFILE))


def log_uniform(lo, hi):
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


elevations = st.one_of(st.sampled_from([math.pi / 2, -math.pi / 2, -math.radians(80)]),
                       st.floats(-math.pi / 2, math.pi / 2))


@st.composite
def tasks(draw, min_distance=1e-3, max_margin=0.5):
    el, az = draw(elevations), draw(st.floats(0.0, 2 * math.pi))
    d = draw(log_uniform(min_distance, 2.0))
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    body = Cylinder(draw(log_uniform(1e-3, 0.05)), draw(log_uniform(0.01, 0.5)), friction=draw(log_uniform(0.05, 2.0)))
    base = Limits()
    limits = Limits(**{k: getattr(base, k) * draw(log_uniform(0.1, 10.0)) for k in base.__dataclass_fields__})
    margin = draw(st.one_of(st.just(0.0), st.floats(0.0, max_margin)))
    return Task(d * u, body, limits, margin=margin)


def describe(task) -> str:
    lim = task.limits
    return (f"delta={np.round(task.delta, 6).tolist()} r={task.body.radius:.4g} h={task.body.height:.4g} "
            f"mu={task.body.friction:.3g} margin={task.margin:.3g} limits=({lim.velocity:.3g}, {lim.acceleration:.3g}, "
            f"{lim.jerk:.3g}, {lim.angular_velocity:.3g}, {lim.angular_acceleration:.3g}, {lim.angular_jerk:.3g})")


def reproducer(task) -> str:
    """The task as a Python expression that rebuilds it exactly (repr of every float)."""
    lim = task.limits
    limits = ", ".join(f"{k}={getattr(lim, k)!r}" for k in lim.__dataclass_fields__)
    b = task.body
    return (f"Task(np.array({[float(v) for v in task.delta]!r}), Cylinder({b.radius!r}, {b.height!r}, {b.mass!r}, "
            f"{b.friction!r}), Limits({limits}), start=np.array({[float(v) for v in task.start]!r}), margin={task.margin!r})")


def reason(res) -> str:
    """A short class of a failure message (for the outcome table)."""
    msg = res.message.lower()
    for key in ("time limit", "budget", "slides", "slide", "lift", "tip", "friction", "deadline", "did not converge", "slower than the analytic", "check", "solver"):
        if key in msg:
            return key
    return msg[:40]


def judged(task, method, **options):
    """Plan and assert the contract: a verified plan, or a typed failure with its reason."""
    import inspect

    test = next((f.function for f in inspect.stack() if f.function.startswith("test_")), "?")
    OUTCOMES[f"plans made by {test}"] += 1
    t0 = time.perf_counter()
    if method == "optimal":
        options.setdefault("time_limit", SAFETY_TIME_LIMIT)
    note(f"planned with {method} {options or ''}: {reproducer(task)}")
    res = plan(task, method, **options)
    if time.perf_counter() - t0 > SLOW_PLAN:
        OUTCOMES[f"  slow {method} plan ({time.perf_counter() - t0:.0f} s, {res.status.value}, {options}): {reproducer(task)}"] += 1
    assert isinstance(res.status, Status)
    if res.ok:
        assert res.check is not None and res.check.passed, res.check.summary()
        assert res.trajectory is not None and math.isfinite(res.duration) and res.duration > 0
        OUTCOMES[f"{method}: verified, {res.status.value}"] += 1
        if method == "optimal" and res.status is Status.FEASIBLE:  # (which plans: their reproducers)
            OUTCOMES[f"  optimal feasible, not shown optimal ({options}): {reproducer(task)}: {res.message[:120]}"] += 1
    else:
        assert res.status in (Status.INFEASIBLE, Status.FAILED)
        assert res.message, "a failure must say why"
        OUTCOMES[f"{method}: {res.status.value} ({reason(res)})"] += 1
        OUTCOMES[f"  {method} {res.status.value}: {describe(task)}: {res.message[:160]}"] += 1
    return res


#: the optimal planner's budget in this suite. Iterations, not seconds, so that a plan is a
#: deterministic function of its task (a wall-clock limit made a mirror pair differ by 2e-6 in
#: the release profile: one of the two ran out of time a round earlier); the time limit is
#: only a safety net. The every-method test keeps to 1500 iterations (about 15 s), which bounds
#: the CI profile to minutes; the other properties use the default budget.
PROPERTY_ITERATIONS = 1500
SAFETY_TIME_LIMIT = 600.0


@examples(24)
@given(tasks())
def test_every_method_verified_or_explained(task):
    results = {m: judged(task, m) for m in ("scurve", "paper")}
    results["optimal"] = judged(task, "optimal", iteration_budget=PROPERTY_ITERATIONS)
    feasible = [r.duration for m, r in results.items() if m != "optimal" and r.ok]
    if results["optimal"].ok and feasible:  # optimal is never slower than a feasible analytic plan
        assert results["optimal"].duration <= min(feasible) * (1 + NEVER_SLOWER_TOL)


@st.composite
def robot_tasks(draw):
    """Lines in any direction from the tray's place in the ready configuration, 2 cm - 0.6 m,
    objects and limits around the paper's (radius 3-20 mm, height 5-40 cm, friction 0.2-1.5,
    limits scaled by 0.3-3, margins 0-0.3). Lines that leave the Panda's workspace are typed
    failures with their reason, like any other."""
    el, az = draw(st.floats(-math.pi / 2, math.pi / 2)), draw(st.floats(0.0, 2 * math.pi))
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    body = Cylinder(draw(log_uniform(3e-3, 0.02)), draw(log_uniform(0.05, 0.4)), friction=draw(log_uniform(0.2, 1.5)))
    base = Limits()
    limits = Limits(**{k: getattr(base, k) * draw(log_uniform(0.3, 3.0)) for k in base.__dataclass_fields__})
    margin = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.3)))
    return Task(draw(log_uniform(0.02, 0.6)) * u, body, limits, margin=margin)


@pytest.mark.slow
@examples(3)
@given(robot_tasks())
def test_robot_plans_verified_or_explained(task):
    """The robot plan's contract (joint-space NLP, 1 kHz Cartesian and joint checks): a verified
    plan or a typed failure with its reason. Found by 65 seeded random robot tasks: a plan that
    ran out of tightening rounds and failed the check
    (toptray.planners.robot_optimal.REPEAT_OVERSHOOT_FACTOR)."""
    judged(task, "optimal", robot="panda")


#: how much faster than the S-curve a level robot plan may be (see LEVEL_FASTER_TOL of
#: test_robot_plan): a lean of LEVEL_BAND (1e-5 rad) is a fraction 1e-5 h_com / r of the
#: tipping-limited acceleration, 6.7e-4 for the slimmest object of robot_tasks (3 mm, 0.4 m),
#: half that in the duration; 1e-3 covers it with room. A plan solved with the relaxed band
#: (``info["level_band"]``, ten times as wide, LEVEL_TRIES) may lean ten times as far: ten times this
LEVEL_FASTER_TOL = 1e-3


@pytest.mark.slow
@examples(2)
@given(robot_tasks())
def test_level_robot_plans_verified_or_explained_and_never_faster_than_the_s_curve(task):
    """With the tray kept level (``tilt=False``) the robot plan keeps the same contract, and a
    verified one is never faster than a feasible S-curve of the same line: the level-tray time
    optimum under the same limits and contact conditions, which the arm can only slow down.
    Found by it: on a 2 cm line with a 3 mm x 5 cm cylinder every try of the level robot NLP
    ran to the 600-iteration cap (the tilting NLP converges in 56 iterations there, and the
    level NLP too once its level rows are dropped, but not with a band of 1e-5 at the nodes in
    place of the equalities, nor with 1e-4 at the interior points); the plan then ended feasible
    or failed, as the contract allows, after 80-160 s. The cause: its optimum has no cruise, and
    the node equalities at the ends of the collapsed intervals nearly repeat each other. Now its
    third try bands the line and level rows of every node (toptray.planners.robot_optimal.LEVEL_TRIES,
    "node bands") and converges. And a 0.53 m line reported infeasible although
    it is reachable (the warm start's IK, now also seeded from the reachability path:
    test_robot_plan's test of it). Release profile, 20 tasks, before the relaxed band: 17
    optimal, 2 feasible (that 2 cm line), 1 infeasible (that line, before the fix), none faster
    than the S-curve; with an intermediate fallback of the first solve (the cruise nodes banded,
    then the relaxed band), 14 optimal and 6 feasible; with them also after a failed warm start of a tightening round
    (LEVEL_WARM_TRY; 2026-12-23), 19 optimal and 1 infeasible (a line joint 2 cannot follow
    with a level tray), none faster than the S-curve, the slowest plans 29-42 s. Since the node
    bands come first on lines shorter than LEVEL_BANDS_FIRST_BELOW (2026-12-24) that 2 cm line
    takes 1.4 s instead of 55 s, and the test runs in the ci profile too (2 examples, 4 s)."""
    from toptray.robot.ocp import LEVEL_BAND

    res = judged(task, "optimal", robot="panda", tilt=False)
    if res.ok:
        scurve = judged(task, "scurve")  # (the S-curve depends on the line's direction and length only)
        if scurve.ok:
            tol = LEVEL_FASTER_TOL * res.info["level_band"] / LEVEL_BAND
            assert res.duration >= scurve.duration * (1 - tol)


# --- monotonicity: more room never makes a plan slower ------------------------------------


def duration_or_none(task, method):
    """T of a usable plan; for ``optimal`` only of a plan that claims optimality. A FEASIBLE
    optimal-method plan says it is NOT optimal (a level-tray optimum the tilted problem did not
    converge from, or a non-converged iterate): monotonicity is a property of optima, and such a
    plan makes no claim to compare (nor does a FAILED one). Found by the release profile: a 1 m line 80 deg downwards
    (r = 1 mm, h = 0.37 m) whose tilted solves end at the iteration cap at mu = 3.6; the
    comparisons skipped so are counted in the outcome table."""
    res = judged(task, method)
    if method == "optimal" and res.status in (Status.FEASIBLE, Status.FAILED):
        OUTCOMES[f"  monotonicity not compared: optimal plan {res.status.value}, not shown optimal"] += 1
        return math.nan  # no claim (None is kept for INFEASIBLE: a loosened task must stay feasible)
    return res.duration if res.ok else None


#: T* of two tasks on the default mesh (N = 15) scatters by the discretisation and the choice
#: among nearby local optima of the non-convex NLP. Found by this suite: r = 49.8 mm against
#: 50 mm (h = 0.135 m, mu = 0.125, friction binding) gave T* 0.19 % slower for the wider base
#: at N = 15, 0.37 % at N = 10, 0.31 % faster at N = 20, and equal (1e-12) at N = 30; the
#: narrower base's plan passes the check for the wider one. 0.5 % covers that scatter.
MESH_SCATTER_TOL = 5e-3


def assert_not_slower(loose, tight, method):
    """T(loose) <= T(tight), within MESH_SCATTER_TOL for the optimizer and to rounding (1e-9)
    for the analytic planners; a task feasible when tight stays feasible when loosened. NaN:
    a plan that makes no optimality claim (see duration_or_none), nothing to compare."""
    tol = MESH_SCATTER_TOL if method == "optimal" else 1e-9
    if tight is None or math.isnan(tight) or (loose is not None and math.isnan(loose)):
        return
    assert loose is not None, "loosening made a feasible task infeasible"
    assert loose <= tight * (1 + tol), (loose, tight)


moderate_tasks = tasks(min_distance=0.01, max_margin=0.3)


ALL = pytest.mark.parametrize("method", ["scurve", "paper", "optimal"])


@ALL
@examples(4)
@given(task=moderate_tasks, k=log_uniform(1.05, 3.0))
def test_wider_base_never_slower(task, k, method):
    wide = task.replace(body=Cylinder(min(task.body.radius * k, 0.05), task.body.height, friction=task.body.friction))
    narrow = task.replace(body=Cylinder(task.body.radius, task.body.height, friction=task.body.friction))
    assert_not_slower(duration_or_none(wide, method), duration_or_none(narrow, method), method)


@ALL
@examples(4)
@given(task=moderate_tasks, k=log_uniform(1.05, 3.0))
def test_more_friction_never_slower(task, k, method):
    b = task.body
    more = task.replace(body=Cylinder(b.radius, b.height, b.mass, b.friction * k))
    assert_not_slower(duration_or_none(more, method), duration_or_none(task, method), method)


@pytest.mark.parametrize("method", ["scurve", "optimal"])
@examples(6)
@given(task=moderate_tasks, name=st.sampled_from(list(Limits.__dataclass_fields__)), k=log_uniform(1.05, 3.0))
def test_looser_limit_never_slower(task, name, k, method):
    """Not for ``paper``: the seed paper's heuristic shapes its lean from the limits and is not
    monotone in them (``toptray bench --suite sensitivity``: the paper's experiment takes
    1.3128 s at a_max = 13 m/s^2 and 1.3206 s at 26 m/s^2); toptray reproduces it as published."""
    from dataclasses import replace

    looser = task.replace(limits=replace(task.limits, **{name: getattr(task.limits, name) * k}))
    assert_not_slower(duration_or_none(looser, method), duration_or_none(task, method), method)


# --- symmetry ------------------------------------------------------------------------------

MIRROR = np.diag([1.0, -1.0, 1.0])  # reflection in the x-z plane


@ALL
@examples(4)
@given(task=moderate_tasks)
def test_mirror_image_task_gives_mirror_image_plan(task, method):
    """Reflecting the line in a vertical plane reflects the plan: same duration, positions
    p' = M p and tray normals n' = M n at every 1 kHz sample (to 1e-9 m / 1e-9). Both tasks are
    the same canonical NLP (a cylinder's contact does not depend on the line's heading), so only
    the round-off of the frame rotation (~1e-15) separates the plans; 1e-9 leaves room for a
    solve that differs in the last bits of its input, far below any wrong sign or axis (O(1))."""
    a = judged(task, method)
    b = judged(task.replace(delta=MIRROR @ task.delta), method)
    assert a.ok == b.ok
    if not a.ok:
        return
    assert abs(a.duration - b.duration) <= 1e-9 * a.duration
    sa, sb = a.trajectory.sample_1khz(), b.trajectory.sample_1khz()
    assert np.allclose(sa.position @ MIRROR.T, sb.position, atol=1e-9)
    assert np.allclose(sa.rotation[:, :, 2] @ MIRROR.T, sb.rotation[:, :, 2], atol=1e-9)
