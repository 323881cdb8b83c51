"""The tilted S-curve start solved in a forked child alongside the paper start
(``plan_optimal(speculate=True)``, used by the robot's warm-start re-plans): the same plan as
solving the starts in turn, bit for bit, whether the child's result is taken, refused for the
iteration budget, or not made (one core)."""

import os

import numpy as np
import pytest

import toptray.planners.optimal as optimal
from toptray.model import Limits, paper_task
from toptray.planners.optimal import plan_optimal
from toptray.planners.robot_optimal import WARM_START_FREE_MIDDLE

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")

# the paper's line with the Cartesian limits of the robot's last warm-start re-plan (rounded):
# the paper start's optimum is slower than the paper plan, so the tilted S-curve start is solved
# too (27 + 4 and 60 + 3 iterations)
REPLAN_LIMITS = Limits(velocity=0.357, acceleration=3.96, jerk=2100.0, angular_velocity=1.55,
                       angular_acceleration=2.74, angular_jerk=1940.0)


def _plan(speculate: bool, **kw):
    task = paper_task().replace(limits=REPLAN_LIMITS)
    # (as the robot's re-plans make it: the middle kept a true cruise, WARM_START_FREE_MIDDLE)
    return plan_optimal(task, N=6, refine=False, steep_cold_start=False, level_start=False, speculate=speculate,
                        free_middle=WARM_START_FREE_MIDDLE, **kw)


def _same(a, b):
    (ta, ia), (tb, ib) = a, b
    assert ta.duration == tb.duration
    for name in ("progress", "lean", "roll"):
        for field in ("breaks", "jerk", "x", "v", "a"):
            assert np.array_equal(getattr(getattr(ta, name), field), getattr(getattr(tb, name), field))
    strip = [{k: v for k, v in r.items() if k != "solve_time"} for r in ia["rounds"]]
    assert strip == [{k: v for k, v in r.items() if k != "solve_time"} for r in ib["rounds"]]
    assert ia["iterations"] == ib["iterations"] and ia["optimal"] == ib["optimal"]


@pytest.fixture
def takes(monkeypatch):
    """What SpeculativeStart.take returned, call by call."""
    seen, real = [], optimal.SpeculativeStart.take

    def spy(self, budget):
        out = real(self, budget)
        seen.append(out is not None)
        return out

    monkeypatch.setattr(optimal.SpeculativeStart, "take", spy)
    return seen


def test_the_speculative_start_gives_the_plan_of_the_starts_in_turn(takes, monkeypatch):
    monkeypatch.setattr(optimal, "usable_cores", lambda: 2)
    in_turn = _plan(False)
    assert {r["start"] for r in in_turn[1]["rounds"]} == {"paper", "scurve"}  # (the task needs both starts)
    _same(_plan(True), in_turn)
    assert takes == [True]  # the child's result was used


def test_a_speculative_result_the_budget_would_have_changed_is_solved_again(takes, monkeypatch):
    """With 60 iterations the paper start leaves 29, fewer than the child spent (63): its result
    is refused and the S-curve start solved in-process with what is left."""
    monkeypatch.setattr(optimal, "usable_cores", lambda: 2)
    in_turn = _plan(False, iteration_budget=60)
    assert {r["start"] for r in in_turn[1]["rounds"]} == {"paper", "scurve"}
    _same(_plan(True, iteration_budget=60), in_turn)
    assert takes == [False]


def test_on_one_core_the_starts_are_solved_in_turn(takes, monkeypatch):
    monkeypatch.setattr(optimal, "usable_cores", lambda: 1)
    monkeypatch.setattr(optimal, "ForkedCall", None)  # (never forked)
    _same(_plan(True), _plan(False))
    assert takes == []
