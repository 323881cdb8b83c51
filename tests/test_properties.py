"""Property tests over the whole input space (hypothesis, fixed seed).

Random tasks over wide ranges — line directions including vertical and steeply downwards,
distances 1 mm - 2 m, radii 1 - 50 mm, heights 1 cm - 0.5 m, friction 0.05 - 2, every limit
scaled over two orders of magnitude, margins 0 - 0.5 — go through every method. Each must
return a plan that passes the independent 1 kHz check, or a typed failure with a reason;
never a plan that fails the check presented as a result, never an unhandled exception.

Profiles (``TOPTRAY_PROPERTY_PROFILE``): ``ci`` (default, a few minutes on 2 cores) and
``release`` (ten times the examples). ``derandomize=True``: the same cases on every run.
The outcome counts are printed at the end of the pytest run.
"""

from __future__ import annotations

import collections
import math
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toptray import Cylinder, Limits, Status, Task, plan
from toptray.planners.optimal import NEVER_SLOWER_TOL

PROFILE = os.environ.get("TOPTRAY_PROPERTY_PROFILE", "ci")
SCALE = {"ci": 1, "release": 10}[PROFILE]


def examples(n: int):
    return settings(max_examples=n * SCALE, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


#: outcome counts "<method>: verified" / "<method>: <status>: <reason>", printed by conftest
OUTCOMES: collections.Counter = collections.Counter()
#: (task, method, message) of every failure, printed by conftest (first few)
FAILURES: list = []


def log_uniform(lo, hi):
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


elevations = st.one_of(st.sampled_from([math.pi / 2, -math.pi / 2, -math.radians(80)]),
                       st.floats(-math.pi / 2, math.pi / 2))


@st.composite
def tasks(draw):
    el, az = draw(elevations), draw(st.floats(0.0, 2 * math.pi))
    d = draw(log_uniform(1e-3, 2.0))
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    body = Cylinder(draw(log_uniform(1e-3, 0.05)), draw(log_uniform(0.01, 0.5)), friction=draw(log_uniform(0.05, 2.0)))
    base = Limits()
    limits = Limits(**{k: getattr(base, k) * draw(log_uniform(0.1, 10.0)) for k in base.__dataclass_fields__})
    margin = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.5)))
    return Task(d * u, body, limits, margin=margin)


def describe(task) -> str:
    lim = task.limits
    return (f"delta={np.round(task.delta, 6).tolist()} r={task.body.radius:.4g} h={task.body.height:.4g} "
            f"mu={task.body.friction:.3g} margin={task.margin:.3g} limits=({lim.velocity:.3g}, {lim.acceleration:.3g}, "
            f"{lim.jerk:.3g}, {lim.angular_velocity:.3g}, {lim.angular_acceleration:.3g}, {lim.angular_jerk:.3g})")


def reason(res) -> str:
    """A short class of a failure message (for the outcome table)."""
    msg = res.message.lower()
    for key in ("slides", "slide", "lift", "tip", "friction", "deadline", "did not converge", "check", "solver"):
        if key in msg:
            return key
    return msg[:40]


def judged(task, method, **options):
    """Plan and assert the contract: a verified plan, or a typed failure with its reason."""
    res = plan(task, method, **options)
    assert isinstance(res.status, Status)
    if res.ok:
        assert res.check is not None and res.check.passed, res.check.summary()
        assert res.trajectory is not None and math.isfinite(res.duration) and res.duration > 0
        OUTCOMES[f"{method}: verified"] += 1
    else:
        assert res.status in (Status.INFEASIBLE, Status.FAILED)
        assert res.message, "a failure must say why"
        OUTCOMES[f"{method}: {res.status.value} ({reason(res)})"] += 1
        FAILURES.append((describe(task), method, res.message))
    return res


@examples(40)
@given(tasks())
def test_every_method_verified_or_explained(task):
    results = {m: judged(task, m) for m in ("scurve", "paper", "optimal")}
    feasible = [r.duration for m, r in results.items() if m != "optimal" and r.ok]
    if results["optimal"].ok and feasible:  # optimal is never slower than a feasible analytic plan
        assert results["optimal"].duration <= min(feasible) * (1 + NEVER_SLOWER_TOL)


# --- monotonicity: more room never makes a plan slower ------------------------------------


def duration_or_none(task, method):
    res = judged(task, method)
    return res.duration if res.ok else None


def assert_not_slower(loose, tight, method):
    """T(loose) <= T(tight), within NEVER_SLOWER_TOL for the local optimizer (see
    toptray.planners.optimal) and to rounding (1e-9) for the analytic planners; a task
    feasible when tight stays feasible when loosened."""
    tol = NEVER_SLOWER_TOL if method == "optimal" else 1e-9
    if tight is None:
        return
    assert loose is not None, "loosening made a feasible task infeasible"
    assert loose <= tight * (1 + tol), (loose, tight)


moderate_tasks = tasks().filter(lambda t: t.distance > 0.01 and t.margin < 0.3)


@examples(6)
@given(moderate_tasks, log_uniform(1.05, 3.0), st.sampled_from(["scurve", "paper", "optimal"]))
def test_wider_base_never_slower(task, k, method):
    wide = task.replace(body=Cylinder(min(task.body.radius * k, 0.05), task.body.height, friction=task.body.friction))
    narrow = task.replace(body=Cylinder(task.body.radius, task.body.height, friction=task.body.friction))
    assert_not_slower(duration_or_none(wide, method), duration_or_none(narrow, method), method)


@examples(6)
@given(moderate_tasks, log_uniform(1.05, 3.0), st.sampled_from(["scurve", "paper", "optimal"]))
def test_more_friction_never_slower(task, k, method):
    b = task.body
    more = task.replace(body=Cylinder(b.radius, b.height, b.mass, b.friction * k))
    assert_not_slower(duration_or_none(more, method), duration_or_none(task, method), method)


@examples(8)
@given(moderate_tasks, st.sampled_from(list(Limits.__dataclass_fields__)), log_uniform(1.05, 3.0),
       st.sampled_from(["scurve", "paper", "optimal"]))
def test_looser_limit_never_slower(task, name, k, method):
    from dataclasses import replace

    looser = task.replace(limits=replace(task.limits, **{name: getattr(task.limits, name) * k}))
    assert_not_slower(duration_or_none(looser, method), duration_or_none(task, method), method)


# --- symmetry ------------------------------------------------------------------------------

MIRROR = np.diag([1.0, -1.0, 1.0])  # reflection in the x-z plane


@examples(6)
@given(moderate_tasks, st.sampled_from(["scurve", "paper", "optimal"]))
def test_mirror_image_task_gives_mirror_image_plan(task, method):
    """Reflecting the line in a vertical plane reflects the plan: same duration, positions
    p' = M p and tray normals n' = M n at every 1 kHz sample (to 1e-9 m / 1e-9)."""
    a = judged(task, method)
    b = judged(task.replace(delta=MIRROR @ task.delta), method)
    assert a.ok == b.ok
    if not a.ok:
        return
    assert abs(a.duration - b.duration) <= 1e-9 * a.duration
    sa, sb = a.trajectory.sample_1khz(), b.trajectory.sample_1khz()
    assert np.allclose(sa.position @ MIRROR.T, sb.position, atol=1e-9)
    assert np.allclose(sa.rotation[:, :, 2] @ MIRROR.T, sb.rotation[:, :, 2], atol=1e-9)
