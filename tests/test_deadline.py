"""A solver call with a wall-clock deadline (forked child): result, time-out, crash."""

import os
import time

import numpy as np
import pytest

from toptray import Status, paper_task, plan
from toptray.deadline import DeadlineExceeded, call_with_deadline

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


def test_result_comes_back():
    out = call_with_deadline(lambda: {"x": np.arange(200_000.0)}, 30)  # larger than a pipe buffer
    assert out["x"][-1] == 199_999.0


def test_stalled_call_is_killed_at_the_deadline():
    t0 = time.monotonic()
    with pytest.raises(DeadlineExceeded):
        call_with_deadline(lambda: time.sleep(30), 0.5)
    assert time.monotonic() - t0 < 10  # killed, not waited for


def test_exception_and_hard_crash_are_reported():
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        call_with_deadline(lambda: 1 / 0, 30)
    with pytest.raises(RuntimeError, match="died"):
        call_with_deadline(lambda: os._exit(7), 30)


def test_fatrop_past_its_deadline_is_a_loud_failure(monkeypatch, capsys, tmp_path):
    """A stalled fatrop solve never becomes a plan: every round times out, the result is
    failed with the solver's status, and the CLI exits 3 without an output file."""
    import toptray.ocp as ocp
    from toptray import cli

    monkeypatch.setattr(ocp, "FATROP_DEADLINE", 1e-4)
    res = plan(paper_task(), "optimal", solver="fatrop")
    assert not res.ok and res.trajectory is None and res.status is Status.FAILED
    assert "deadline exceeded" in res.message
    assert {r["status"] for r in res.info["rounds"]} == {"deadline exceeded"}
    out = tmp_path / "never.csv"
    assert cli.main(["plan", "--solver", "fatrop", "--out", str(out)]) == 3
    assert not out.exists()
    assert "deadline exceeded" in capsys.readouterr().err


def test_a_fatrop_solve_is_stopped_at_the_plans_time_limit(monkeypatch):
    """--time-limit bounds a running fatrop solve too (not only the start of the next one): every
    fatrop call gets at most the time left of the plan's limit as its deadline, never the
    60 s default."""
    import toptray.ocp as ocp

    given, real = [], ocp.call_with_deadline

    def recording(fn, seconds):
        given.append(seconds)
        return real(fn, seconds)

    monkeypatch.setattr(ocp, "call_with_deadline", recording)
    limit = 5.0
    plan(paper_task(), "optimal", solver="fatrop", time_limit=limit)
    assert given and all(ocp.MIN_FATROP_DEADLINE <= s <= limit for s in given)
    assert ocp.fatrop_deadline(1e3) == ocp.FATROP_DEADLINE and ocp.fatrop_deadline(-1.0) == ocp.MIN_FATROP_DEADLINE


def test_iteration_deadline_stops_ipopt_between_iterations_and_keeps_the_iterate():
    """IterationDeadline on Rosenbrock's function (minimum (1, 1)): with no deadline IPOPT
    converges there; with a deadline already past it stops at iteration 0 with
    User_Requested_Stop and returns the initial point, not a NaN."""
    import casadi as ca

    from toptray.deadline import TIME_UP_STATUS, IterationDeadline

    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    stop = IterationDeadline(2, 1, 1)
    nlp = {"x": x, "p": p, "f": (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2, "g": x[0] + x[1] + p}
    solver = ca.nlpsol("rosenbrock", "ipopt", nlp, {"iteration_callback": stop, "ipopt.print_level": 0,
                                                    "print_time": False, "ipopt.sb": "yes"})
    x0 = [-1.2, 1.0]
    sol = solver(x0=x0, p=0, lbg=-10, ubg=10)
    assert solver.stats()["success"]
    assert np.allclose(np.array(sol["x"]).ravel(), [1.0, 1.0], atol=1e-6)  # IPOPT's tol 1e-8 on the KKT error
    with stop.within(0.0):
        sol = solver(x0=x0, p=0, lbg=-10, ubg=10)
    assert stop.deadline == float("inf")
    st = solver.stats()
    assert st["return_status"] == TIME_UP_STATUS == "User_Requested_Stop" and not st["success"]
    assert st["iter_count"] == 0
    assert np.array_equal(np.array(sol["x"]).ravel(), x0)


def test_a_cancelled_forked_call_is_killed_and_reaped():
    from toptray.deadline import ForkedCall

    t0 = time.monotonic()
    call = ForkedCall(lambda: time.sleep(30))
    pid = call._pid
    call.cancel()
    assert time.monotonic() - t0 < 10  # killed, not waited for
    with pytest.raises(ChildProcessError):  # reaped: no zombie left
        os.waitpid(pid, 0)
    with pytest.raises(RuntimeError, match="cancelled"):
        call.result()
    call.cancel()  # (a second cancel is a no-op)
