"""Fault injection: solver failures, NaN from a stage, interrupted runs, full disks.

Each fault must end in a typed failure (status FAILED / INFEASIBLE, exit 3) or a clear input /
output error (exit 2) — never a plan presented as a result, never a partial file left where a
result would be, never a lost finished row of a resumable table.
"""

import csv
import errno
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from toptray import InvalidInput, Status, cli, paper_task, plan
from toptray.trajectory import Trajectory


def _nan_solve(*args, **kwargs):
    """A solver that claims success and returns NaN (a broken stage, a lying plugin)."""
    w0 = args[1]
    lbg = args[6]
    nan = np.full(w0.size, np.nan)
    return nan, np.full(lbg.size, np.nan), nan, np.full(lbg.size, np.nan), np.nan, \
        {"success": True, "return_status": "Solve_Succeeded", "iter_count": 1}, 0.0


def test_nan_from_the_nlp_is_a_failed_plan(monkeypatch, capsys, tmp_path):
    import toptray.ocp as ocp

    monkeypatch.setattr(ocp, "scaled_solve", _nan_solve)
    res = plan(paper_task(), "optimal")
    # FAILED, not INFEASIBLE: a solver without a usable iterate proves nothing about the task
    # (the paper's experiment has verified plans)
    assert not res.ok and res.status is Status.FAILED and res.trajectory is None
    assert "solver failed" in res.message
    assert res.info["rounds"]  # the solves made (here claiming success), for a user to inspect
    out = tmp_path / "p.csv"
    assert cli.main(["plan", "--out", str(out)]) == 3
    assert not out.exists() and os.listdir(tmp_path) == []
    assert capsys.readouterr().err.count("\n") == 1


def test_nan_from_the_robot_nlp_is_a_failed_plan_not_an_unreachable_line(monkeypatch, capsys):
    """The robot NLP returns NaN from every solve: FAILED (exit 3) with the solver named; the
    same line is reachable (its plan is verified in test_robot_plan), so INFEASIBLE would be
    a false claim."""
    import toptray.robot.ocp as robot_ocp

    monkeypatch.setattr(robot_ocp, "scaled_solve", _nan_solve)
    res = plan(paper_task(), "optimal", robot="panda")
    assert not res.ok and res.status is Status.FAILED and res.trajectory is None
    assert "robot-level solver failed" in res.message
    assert res.info["rounds"]
    assert cli.main(["plan", "--robot", "panda"]) == 3
    assert "no feasible plan (failed)" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["scurve", "paper", "optimal"])
def test_nan_in_the_samples_fails_the_independent_check(method, monkeypatch):
    orig = Trajectory.sample_1khz

    def poisoned(self, *a, **k):
        smp = orig(self, *a, **k)
        smp.acceleration[len(smp.t) // 2, 0] = np.nan
        return smp

    monkeypatch.setattr(Trajectory, "sample_1khz", poisoned)
    res = plan(paper_task(), method)
    assert not res.ok and res.status is Status.FAILED
    assert "non-finite" in res.message or "check" in res.message


def test_nan_warm_start_is_survived_or_explained(monkeypatch):
    """The paper plan (the warm start) returns NaN progress: the optimizer must either recover
    (from its S-curve fallback start) with a verified plan or fail loudly."""
    import toptray.planners.optimal as opt

    def nan_paper(task):
        traj, info = opt.plan_scurve(task)
        traj.progress.x[:] = np.nan
        return traj, {**info, "phase_times": (np.nan, np.nan, np.nan)}

    monkeypatch.setattr(opt, "plan_paper", nan_paper)
    res = plan(paper_task(), "optimal")
    assert (res.ok and res.check.passed) or (res.status in (Status.FAILED, Status.INFEASIBLE) and res.message)


def test_full_disk_leaves_no_file(monkeypatch, capsys, tmp_path):
    """ENOSPC half-way through the CSV: exit 2, a one-line error, nothing at --out or beside it."""
    real = np.savetxt

    def full(f, table, **kw):
        real(f, table[:10], **kw)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savetxt", full)
    out = tmp_path / "plan.csv"
    assert cli.main(["plan", "--method", "scurve", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "No space left" in err and err.count("\n") == 1
    assert os.listdir(tmp_path) == []


def test_failed_plot_removes_the_csv_of_the_same_command(monkeypatch, capsys, tmp_path):
    import toptray.plot as plot

    def broken(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plot, "plot_result", broken)
    out, png = tmp_path / "p.csv", tmp_path / "p.png"
    assert cli.main(["plan", "--method", "scurve", "--out", str(out), "--plot", str(png)]) == 2
    capsys.readouterr()
    assert os.listdir(tmp_path) == []


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_killed_sweep_resumes_without_losing_or_repeating_a_row(tmp_path):
    """A real kill (SIGKILL) of a running sweep: the finished rows stay as they were, the
    resumed run does only the rest, every task ends up exactly once."""
    out = tmp_path / "s.csv"
    argv = [sys.executable, "-m", "toptray.cli", "sweep", "--grid", "dx=0.2:0.6:5,radius=0.008", "--method", "optimal",
            "--out", str(out), "--jobs", "1"]
    p = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not out.exists() or len(_rows(out)) < 2):
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    before = _rows(out)
    assert 2 <= len(before) < 5, "the kill should land mid-sweep"
    assert subprocess.run(argv, cwd=tmp_path, capture_output=True, timeout=300).returncode == 0
    after = _rows(out)
    assert len(after) == 5 and len({r["dx"] for r in after}) == 5
    assert after[: len(before)] == before


def test_time_limit_stops_new_solves_and_says_so():
    """A budget that ends during the first solve: no tightening round or further start
    begins; the plan is either verified as it stands or fails naming the time limit."""
    res = plan(paper_task(), "optimal", time_limit=1e-3)
    assert len(res.info["rounds"]) == 1
    assert (res.ok and res.check.passed) or (res.status is Status.FAILED and "time limit" in res.message)


def test_iteration_budget_stops_new_solves_and_says_so():
    """The same with the deterministic budget: one iteration lets the first solve run to its
    end, and nothing after it begins."""
    res = plan(paper_task(), "optimal", iteration_budget=1)
    assert len(res.info["rounds"]) == 1
    assert (res.ok and res.check.passed) or (res.status is Status.FAILED and "budget of 1 iterations" in res.message)
    with pytest.raises(InvalidInput, match="iteration budget"):
        plan(paper_task(), "optimal", iteration_budget=0)


def test_a_crashed_last_start_keeps_the_earlier_starts_iterate(monkeypatch):
    """No start converges (every try stopped after one iteration) and the starts after the first
    crash (NaN): the result is the first start's last iterate, labelled as not optimal, not
    'no usable iterate'."""
    import toptray.ocp as ocp_mod
    import toptray.planners.optimal as opt_mod

    one = {"ipopt.max_iter": 1}
    monkeypatch.setattr(ocp_mod, "ATTEMPTS", {k: {**v, **one} for k, v in ocp_mod.ATTEMPTS.items()})
    monkeypatch.setattr(opt_mod, "CAP_STATUS", "not polished in this test")
    fresh = ocp_mod.TrayOCP(15, 2, "ipopt", tuple(one.items()))
    monkeypatch.setattr(opt_mod, "get_ocp", lambda *args, **kwargs: fresh)
    real, calls = ocp_mod.scaled_solve, []

    def first_start_only(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs) if len(calls) <= len(ocp_mod.ATTEMPTS) else _nan_solve(*args, **kwargs)

    monkeypatch.setattr(ocp_mod, "scaled_solve", first_start_only)
    res = plan(paper_task(), "optimal")
    assert res.trajectory is not None and res.status is not Status.OPTIMAL
    assert "did not converge" in res.message
    assert {r["start"] for r in res.info["rounds"]} > {"paper"}  # the later starts ran (and crashed)


def test_a_crashed_last_robot_start_keeps_the_earlier_starts_iterate(monkeypatch):
    """The robot NLP: the first start's tries end without converging (the first solve's real
    iterate, reported as stopped at the cap: its three tries, with TILTING_TRIES), every later
    solve crashes (NaN). The result is that iterate, labelled as not converged, not 'no usable
    iterate'."""
    import toptray.robot.ocp as robot_ocp

    real, outputs = robot_ocp.scaled_solve, []

    def not_converged_then_nan(*args, **kwargs):
        if len(outputs) >= 3:
            return _nan_solve(*args, **kwargs)
        out = outputs[0] if outputs else real(*args, **kwargs)
        outputs.append(out)
        stats = {**out[5], "success": False, "return_status": "Maximum_Iterations_Exceeded"}
        return (*out[:5], stats, out[6])

    monkeypatch.setattr(robot_ocp, "scaled_solve", not_converged_then_nan)
    res = plan(paper_task(), "optimal", robot="panda")
    assert res.trajectory is not None and res.status is not Status.OPTIMAL
    assert "did not converge (Maximum_Iterations_Exceeded)" in res.message
    assert res.info["return_status"] == "Maximum_Iterations_Exceeded" and not res.info["optimal"]
    assert {r["start"] for r in res.info["rounds"]} == {"paper", "scurve"}


def test_a_robot_try_that_crashes_after_an_unconverged_one_keeps_that_iterate(monkeypatch):
    """Within one solve of the robot NLP: the first try ends without converging (its real
    iterate, reported as stopped at the cap) and every further try crashes (NaN, claiming
    success). The plan is that first try's iterate, labelled as not converged and judged by the
    check (its rounds say which iterate was kept), not 'no usable iterate'."""
    import toptray.robot.ocp as robot_ocp

    real, first = robot_ocp.RobotOCP.solve, {}

    def first_try_unconverged_then_nan(self, *args, **kwargs):
        # (each NLP's first real solve stands for all its first tries: the test is of what the
        # planner does with them, and the robot NLP's solves are slow)
        out = first[id(self)] if id(self) in first else first.setdefault(id(self), real(self, *args, **kwargs))
        warm = len(args) > 5 and args[5] is not None or kwargs.get("lam") is not None
        if kwargs.get("attempt", "kkt-error") == "kkt-error" and not warm:
            return {**out, "success": False, "status": "Maximum_Iterations_Exceeded"}
        nan = np.full(out["w"].size, np.nan)
        return {**out, "w": nan, "X": np.full(out["X"].shape, np.nan), "U": np.full(out["U"].shape, np.nan),
                "success": True, "status": "Solve_Succeeded"}

    monkeypatch.setattr(robot_ocp.RobotOCP, "solve", first_try_unconverged_then_nan)
    res = plan(paper_task(), "optimal", robot="panda")
    assert res.trajectory is not None and res.status is not Status.OPTIMAL
    assert res.check is not None and not res.info["optimal"]
    assert "did not converge (Maximum_Iterations_Exceeded)" in res.message
    kept = [r for r in res.info["rounds"] if "the iterate of kkt-error kept" in r["status"]]
    assert kept and all(r["success"] is False for r in kept)


def test_time_limit_stops_a_running_ipopt_solve_and_keeps_its_iterate(monkeypatch):
    """The clock is made to jump past the limit at the second look of the first solve
    (iteration DEADLINE_CHECK_STEP): IPOPT stops there (TIME_UP_STATUS), nothing else
    begins, and the stopped iterate is returned, judged by the check and never labelled optimal,
    with the time limit named."""
    import time

    from toptray.deadline import TIME_UP_STATUS, IterationDeadline
    from toptray.ocp import DEADLINE_CHECK_STEP

    real_clock, real_eval, skip, looks = time.monotonic, IterationDeadline.eval, [0.0], []
    monkeypatch.setattr(time, "monotonic", lambda: real_clock() + skip[0])

    def eval_with_a_jump(self, arg):
        looks.append(1)
        if len(looks) == 2:
            skip[0] = 1e6
        return real_eval(self, arg)

    monkeypatch.setattr(IterationDeadline, "eval", eval_with_a_jump)
    res = plan(paper_task(), "optimal", time_limit=30.0)
    rounds = res.info["rounds"]
    assert len(rounds) == 1 and rounds[0]["status"] == TIME_UP_STATUS
    assert rounds[0]["iterations"] == DEADLINE_CHECK_STEP
    assert res.trajectory is not None and res.status in (Status.FAILED, Status.FEASIBLE)
    assert "30 s time limit ran out" in res.message and "while tightening" not in res.message
    assert res.info["converged"] is False  # (what the robot's warm start reads of such a plan)


def test_no_time_limit_is_none():
    res = plan(paper_task(), "optimal", time_limit=None)
    assert res.status is Status.OPTIMAL and res.check.passed
