"""The time-optimal planner: exact S-curve without tilt, never slower than the analytic plans,
feasible at 1 kHz, tilting only in the line's vertical plane, loud failures."""

import numpy as np
import pytest

from conftest import LINES, level_limits_closed_form, line_task, ruckig_duration
from toptray import Status, check_csv, paper_task, plan
from toptray.model import Cylinder, Limits, Task
from toptray.ocp import NX, MotionScales, exact_phase_layout, get_ocp
from toptray.planners.optimal import (DEFAULT_N, EXACT_START, ITERATION_BUDGET, MAX_ROUNDS, NEVER_SLOWER_TOL,
                                     STEEP_LINES, TIME_LIMIT, Budget, _reference_plan, _solve_from, steep_line)
from toptray.planners.paper import plan_paper
from toptray.planners.scurve_planner import plan_scurve

ruckig = pytest.importorskip("ruckig")


def ruckig_scurve(task):
    """Reference S-curve from ruckig with the closed-form level-tray limits (physics note)."""
    a_acc, a_dec = level_limits_closed_form(task)
    return ruckig_duration(task.distance, task.limits.velocity, a_acc, a_dec, task.limits.jerk)


@pytest.mark.parametrize("name", [n for n in LINES if not n.startswith("vertical")])
def test_no_tilt_optimum_is_the_exact_scurve(name):
    """The issue's bar is 0.2 % of ruckig; the mesh carries these S-curves exactly, and the
    solve starts there (EXACT_START). 1e-6: the solver's tolerance (1e-9 scaled) and the jerk
    regularization (REG = 1e-9) move T* by about 1e-8 (measured: at most 8e-9); the earlier
    start from afar ended in neighbouring local optima up to 3.2e-4 above ruckig."""
    task = line_task(name)
    res = plan(task, "optimal", tilt=False)
    assert res.status is Status.OPTIMAL, res.message
    assert res.info["rounds"][0]["attempt"] == EXACT_START
    ref = ruckig_scurve(task)
    assert abs(res.duration - ref) / ref < 1e-6
    assert res.check.metrics["max_tilt_deg"] == 0.0


@pytest.mark.parametrize("switches, T, ramp_max", [
    ((0.01885, 0.16178), 0.18063, 0.01204),  # jerk phases longer than the ramp bound
    ((0.00014, 0.68292), 0.68306, 0.0487),   # the paper's line: 0.14 ms jerk phases
    ((0.05,), 0.1, 0.01),                    # acceleration limit not reached: one switch
])
def test_exact_phase_layout_puts_every_switch_on_a_node(switches, T, ramp_max):
    """The layout's nodes r0 + k h (k = 0..N) carry each switch to rounding, its ramps are
    within [0, ramp_max] and it spans the phase (the definitions, independent of how the
    layout is searched)."""
    N = 15
    r0, h, r1 = exact_phase_layout(switches, T, N, ramp_max)
    assert h > 0 and 0 <= r0 <= ramp_max and 0 <= r1 <= ramp_max
    assert r0 + N * h + r1 == pytest.approx(T, rel=1e-12)
    nodes = r0 + h * np.arange(N + 1)
    for s in switches:
        assert np.min(np.abs(nodes - s)) < 1e-12 * T


def test_exact_phase_layout_says_when_there_is_none():
    """Jerk phases of 3.9 and 3.9 intervals around 7.2 (a 0.107 s phase of a near-vertical
    line, found on random tasks) fit no layout with ramps of at most 0.0071 s: worked by hand,
    k1 = 3 needs r1 < 0 and k1 = 4 needs r1 = 0.0086 s."""
    assert exact_phase_layout((0.02774414, 0.07902891), 0.10677305, 15, 0.0071182) is None
    assert exact_phase_layout((), 0.1, 15, 0.01) is None  # no switch: every layout carries it


def test_the_scurve_guess_is_exact_and_the_paper_guess_is_not():
    """gap_residual of the guesses: the S-curve on an exact layout satisfies the collocation
    to rounding; the paper plan (151 jerk segments) cannot be carried by 35 intervals."""
    task = paper_task()
    ocp = get_ocp(15, 2)
    a_acc, a_dec = level_limits_closed_form(task)
    ramps = (a_acc / task.limits.jerk, a_dec / task.limits.jerk)
    s_traj, s_info = plan_scurve(task)
    h_ref = max(s_info["phase_times"][0], s_info["phase_times"][2]) / ocp.N
    X, U = ocp.guess(s_traj.progress, None, s_info["phase_times"], ramps, ramp_max=h_ref, exact=True)
    assert ocp.gap_residual(X, U) < 1e-12
    p_traj, p_info = plan_paper(task)
    X, U = ocp.guess(p_traj.progress, p_traj.lean, p_info["phase_times"], ramps, ramp_max=h_ref, exact=True)
    assert ocp.gap_residual(X, U) > 1e-4


def _near_vertical_task():
    """A line 86 deg downwards with random limits (found on random tasks): the tilted optimum
    from the paper start converges 4.7e-5 above the S-curve, within NEVER_SLOWER_TOL."""
    el = np.radians(-86.0887)
    return Task(delta=0.088107 * np.array([np.cos(el), 0.0, np.sin(el)]), body=Cylinder(0.022364, 0.222543, friction=0.98703),
                limits=Limits(velocity=0.396305, acceleration=5.53279, jerk=358.366, angular_velocity=0.905315,
                              angular_acceleration=8.49782, angular_jerk=504.858), margin=0.272294)


def test_an_optimum_within_the_tolerance_above_the_scurve_gives_way_to_the_scurve_start():
    """The near-vertical task's optimum was returned 4.7e-5 above the S-curve; now the exact
    level-tray start and its tilted re-solve end at the S-curve (1e-9: rounding and the
    regularization, see the no-tilt test)."""
    task = _near_vertical_task()
    res = plan(task, "optimal")
    assert res.status is Status.OPTIMAL, res.message
    scurve = plan(task, "scurve").duration
    assert res.duration <= scurve * (1 + 1e-9)
    assert any(r.get("attempt") == EXACT_START for r in res.info["rounds"])


def test_a_level_start_whose_s_curve_needs_longer_ramps_is_still_exact():
    """A line 87 deg upwards with a low jerk limit (110 m/s^3; found on random tasks): no layout
    carries the S-curve's switches with ramps of at most h_ref, so its optimum stayed 8.0e-5
    above the S-curve; with the ramp bound relaxed for the level-tray start
    (EXACT_RAMP_FACTORS) the exact start and its tilted re-solve end at the S-curve (1e-9 as
    above)."""
    el = np.radians(86.8413)
    task = Task(delta=0.090306 * np.array([np.cos(el), 0.0, np.sin(el)]), body=Cylinder(0.019764, 0.314547, friction=0.412403),
                limits=Limits(velocity=0.24278, acceleration=3.07204, jerk=110.727, angular_velocity=2.26216,
                              angular_acceleration=4.73043, angular_jerk=169.420))
    res = plan(task, "optimal")
    assert res.status is Status.OPTIMAL, res.message
    assert res.duration <= plan(task, "scurve").duration * (1 + 1e-9)
    assert any(r.get("attempt") == EXACT_START and r["success"] for r in res.info["rounds"])


def test_level_tray_plan_writes_nothing_to_stderr(capfd):
    """CasADi counts the fixed tilt states as equalities and warned on every level-tray solve
    that the NLP is overconstrained (673 for 500 variables at N = 15): a false alarm, as IPOPT
    removes fixed variables. The solve must stay silent (capfd: Python's and the C level's)."""
    res = plan(paper_task(), "optimal", tilt=False)
    assert res.status is Status.OPTIMAL, res.message
    err = capfd.readouterr().err
    assert err == "", err


def test_other_stderr_output_of_a_solve_passes_through(capsys):
    """Only the false alarm is dropped; anything else written to stderr during a solve is kept,
    in order."""
    import sys

    from toptray.ocp import FIXED_VARIABLE_WARNING, without_fixed_variable_warning

    with without_fixed_variable_warning():
        sys.stderr.write("first\n")
        sys.stderr.write(f'CasADi - WARNING("{FIXED_VARIABLE_WARNING}: There are 9 equality constraints")\n')
        sys.stderr.write("CasADi - WARNING(something else)\n")
    assert capsys.readouterr().err == "first\nCasADi - WARNING(something else)\n"


@pytest.mark.parametrize("name", sorted(LINES))
def test_optimal_never_slower_than_paper_or_scurve_and_feasible_at_1khz(name, tmp_path):
    task = line_task(name)
    res = plan(task, "optimal")
    assert res.status is Status.OPTIMAL, res.message
    m = res.check.metrics
    # the planner tightens until the 1 kHz samples satisfy every bound to 1e-6 relative
    assert m["max_cop_ratio"] <= 1 + 1e-6
    assert m["max_friction_ratio"] <= 1 + 1e-6
    assert m["min_normal_force"] > 0
    best = min(plan(task, "paper").duration, plan(task, "scurve").duration)
    # NEVER_SLOWER_TOL (1e-3): the reason is stated in toptray.planners.optimal
    assert res.duration <= best * (1 + 1e-3)
    path = tmp_path / "opt.csv"
    res.trajectory.to_csv(path)
    assert check_csv(path, task).passed


@pytest.mark.parametrize("name", ["paper", "horizontal", "up45_sideways", "down30"])
def test_optimal_faster_than_paper_where_tilting_helps(name):
    task = line_task(name)
    assert plan(task, "optimal").duration < 0.99 * plan(task, "paper").duration


def test_only_the_lean_in_the_vertical_plane_pays():
    """The tray may roll about the line's horizontal direction too; the plan does not (its
    fields say so; that the solver finds rolling does not pay is the rolled-start test below)."""
    for name in ("paper", "up45_sideways"):
        res = plan(line_task(name), "optimal")
        assert res.info["roll"] is True
        assert res.info["max_roll_deg"] < 1e-3
        assert res.trajectory.roll is not None
        assert np.max(np.abs(res.trajectory.roll.x)) < 1e-5


def _rolled(ocp, sol, amplitude):
    """The states and jerks of a solution with the roll replaced by psi(t) = A sin^2(pi t / T)
    (level at both ends, its jerks the differences of psi'' over the intervals)."""
    X, U = sol.X.copy(), sol.U.copy()
    h = X[:-1, NX]
    t = np.concatenate([[0.0], np.cumsum(h)])
    w = np.pi / t[-1]
    X[:, 6] = amplitude * np.sin(w * t) ** 2
    X[:, 7] = amplitude * w * np.sin(2 * w * t)
    X[:, 8] = 2 * amplitude * w**2 * np.cos(2 * w * t)
    X[[0, -1], 6:9] = 0.0
    U[:, 2] = np.where(h > 0, np.diff(X[:, 8]) / np.maximum(h, 1e-12), 0.0)
    return ocp.pack(X, U)


@pytest.mark.parametrize("name", ["paper", "up45_sideways"])
def test_a_rolled_start_comes_back_level_sideways(name):
    """The plan's zero roll alone shows nothing: every start is mirror-symmetric about the
    line's vertical plane (roll 0), and so are the problem and hence IPOPT's iterates, so the
    roll stays exactly 0. From a start rolled by up to 5 deg (the symmetry broken) the solver
    itself finds that rolling does not pay: it converges with the roll back at 0 (1e-3 deg: the
    plan's own bound above; measured below 1e-12) and no faster than the roll-free optimum
    (measured: the same T* to 1e-14 on the paper's line, a neighbouring optimum 3.4e-5 slower
    sideways, within NEVER_SLOWER_TOL)."""
    task = line_task(name)
    ocp = get_ocp(DEFAULT_N)
    ref_name, ref_traj, ref_info = _reference_plan(task)
    roll_free, sol, _, _, _, unit = _solve_from(task, ocp, ref_name, ref_traj, ref_info, True, True, MAX_ROUNDS,
                                                Budget(TIME_LIMIT, ITERATION_BUDGET))
    assert sol.success and np.max(np.abs(sol.X[:, 6])) == 0.0  # (the symmetric start)
    w0 = _rolled(ocp, sol, np.radians(5.0))
    assert np.degrees(np.max(np.abs(w0[ocp._xi[:, 6]]))) > 2.0  # (the nodes miss the peak, mid-cruise)
    traj, sol, rounds, _, _, _ = _solve_from(task, ocp, "rolled", None, None, True, True, MAX_ROUNDS,
                                             Budget(TIME_LIMIT, ITERATION_BUDGET), initial=(w0, *unit))
    assert rounds[-1]["success"], rounds
    assert np.degrees(np.max(np.abs(sol.X[:, 6]))) < 1e-3
    assert np.max(np.abs(traj.roll.x)) < 1e-5
    assert traj.duration >= roll_free.duration * (1 - 1e-9)
    assert traj.duration <= roll_free.duration * (1 + NEVER_SLOWER_TOL)


@pytest.mark.parametrize("name", ["paper", "up45_sideways"])
def test_the_free_middle_keeps_the_roll_at_zero_and_a_rolled_start_comes_back(name, monkeypatch):
    """The free-middle re-solve of a true-cruise optimum without roll keeps the roll at zero
    (FREE_MIDDLE_FIXES_ZERO_ROLL; info["middle"]["roll"] False): a KKT point of the problem with
    the roll free, by the mirror symmetry of the task. Shown two ways: (1) with the roll left free
    (the switch off) the re-solve's iterates keep it exactly at zero, to the same optimum
    (1e-7 relative: two iterate sequences to IPOPT's tolerance of 1e-9 on the scaled problem;
    measured 3.7e-9 and 4.0e-9); (2) from that optimum rolled by up to 5 deg, the free problem
    with the roll free converges back to a plan without roll (1e-3 deg, as the rolled-start test
    above; measured below 1e-12 deg), no faster than the plan (the roll does not pay there
    either; measured 4e-9 slower, the roll-free iterates' optimum)."""
    import toptray.planners.optimal as opt_mod

    task = line_task(name)
    fixed = plan(task, "optimal")
    assert fixed.info["middle"]["free"] is True and fixed.info["middle"]["roll"] is False
    assert fixed.info["max_roll_deg"] == 0.0
    monkeypatch.setattr(opt_mod, "FREE_MIDDLE_FIXES_ZERO_ROLL", False)
    free = plan(task, "optimal")
    assert free.info["middle"]["free"] is True and free.info["middle"]["roll"] is True
    assert free.info["max_roll_deg"] == 0.0
    assert abs(free.duration / fixed.duration - 1) <= 1e-7
    monkeypatch.undo()

    ocp = get_ocp(DEFAULT_N)
    ref_name, ref_traj, ref_info = _reference_plan(task)
    budget = Budget(TIME_LIMIT, ITERATION_BUDGET)
    tc = _solve_from(task, ocp, ref_name, ref_traj, ref_info, True, True, MAX_ROUNDS, budget)
    (traj0, sol0, _, margin, limits, _), record, ocp_free = opt_mod._free_the_middle(
        task, ocp, True, MAX_ROUNDS, budget, tc[:5] + (None,), tc[5], [], "auto")
    assert record["free"] and record["roll"] is False and not opt_mod.rolls(sol0)
    w0 = _rolled(ocp_free, sol0, np.radians(5.0))
    h_ref, _, ramp_max = tc[5]
    scale = MotionScales.from_plan(tc[0].progress, tc[0].lean, task.limits, quantities=opt_mod.FREE_MIDDLE_SCALES)
    traj, sol, rounds, _, _, _ = _solve_from(
        task, ocp_free, "rolled", None, None, True, True, MAX_ROUNDS, Budget(TIME_LIMIT, ITERATION_BUDGET),
        initial=(w0, h_ref, scale, ramp_max), free_middle=True, tightened_bounds=(margin, limits),
        first_attempt=opt_mod.FREE_MIDDLE_FIRST_TRY)
    assert rounds[-1]["success"], rounds
    assert np.degrees(np.max(np.abs(sol.X[:, 6]))) < 1e-3
    assert traj.duration >= traj0.duration * (1 - 1e-9)
    assert traj.duration <= traj0.duration * (1 + NEVER_SLOWER_TOL)


def test_a_failed_warm_start_of_a_tightening_round_falls_back_on_the_tries(monkeypatch):
    """The paper experiment's true cruise needs a tightening round (its 1 kHz contact excess);
    that round's primal-dual warm start made to stop after one iteration: the round goes on
    with the tries of ATTEMPTS from the same point (TIGHTENING_TRIES), the first of which
    converges, and the plan is optimal and verified, as fast as the default one (1e-4: another
    way to the same tightened optimum and the same free-middle re-solve after it; measured
    3e-16), not the cold start's or a failure."""
    import toptray.ocp as ocp_mod

    default = plan(paper_task(), "optimal")
    tc = [r for r in default.info["rounds"] if r["start"] == "paper"]
    assert [r["attempt"] for r in tc] == ["quasi-newton", "warm start"], tc
    monkeypatch.setattr(ocp_mod, "WARM_START_OPTIONS", {**ocp_mod.WARM_START_OPTIONS, "ipopt.max_iter": 1})
    get_ocp.cache_clear()  # (NLPs whose warm solver was built with the real options)
    try:
        res = plan(paper_task(), "optimal")
    finally:
        monkeypatch.undo()
        get_ocp.cache_clear()
    tc = [r for r in res.info["rounds"] if r["start"] == "paper"]
    assert [r["attempt"] for r in tc][:3] == ["quasi-newton", "warm start", "quasi-newton"], tc
    assert not tc[1]["success"] and tc[2]["success"] and tc[2]["margin"] == tc[1]["margin"] > tc[0]["margin"]
    assert res.status is Status.OPTIMAL and res.check.passed
    assert abs(res.duration / default.duration - 1) <= 1e-4


def test_paper_experiment_reductions():
    """r = 4 mm optimal against r = 3 mm scurve (the paper reports 47.2 % for its planner)."""
    opt4 = plan(paper_task(radius=0.004), "optimal")
    s3 = plan(paper_task(radius=0.003), "scurve")
    assert opt4.ok and s3.ok
    assert 1 - opt4.duration / s3.duration > 0.3


def test_margin_is_respected():
    res = plan(paper_task(margin=0.1), "optimal")
    assert res.ok
    assert res.check.metrics["max_cop_ratio"] <= 0.9 * (1 + 1e-6)


def test_solver_failure_is_loud(monkeypatch):
    """Fault injection: an iteration limit of 2 on every try (the tries' own caps included)
    cannot converge; the result must not be OPTIMAL and a plan that fails the check must not be
    usable."""
    from toptray import ocp as ocp_mod
    from toptray.planners import optimal as opt_mod

    two = {"ipopt.max_iter": 2}
    for tries in ("ATTEMPTS", "NEAR_ATTEMPTS"):
        monkeypatch.setattr(ocp_mod, tries, {k: {**v, **two} for k, v in getattr(ocp_mod, tries).items()})
    build = ocp_mod.TrayOCP(6, 1, "ipopt", tuple(two.items()))
    orig = opt_mod.get_ocp
    opt_mod.get_ocp = lambda N, interior, solver, *rest: build
    try:
        res = plan(paper_task(), "optimal")
    finally:
        opt_mod.get_ocp = orig
    assert res.status is not Status.OPTIMAL
    assert "converge" in res.message or "check" in res.message
    if res.status is Status.FAILED:
        assert not res.ok


@pytest.mark.slow
def test_fatrop_solves_the_same_problem():
    res = plan(paper_task(), "optimal", solver="fatrop")
    assert res.status is Status.OPTIMAL, res.message
    # (the free-middle re-solve is IPOPT's only: FREE_MIDDLE_SOLVERS)
    assert res.info["middle"] == {"free": False, "note": "the free-middle re-solve is made with ipopt only"}
    assert all(r["start"] != "free middle" for r in res.info["rounds"])
    ipopt = plan(paper_task(), "optimal")
    # different local solvers of a non-convex NLP: the same optimum to within 2 %
    assert res.duration == pytest.approx(ipopt.duration, rel=2e-2)


def test_exactly_at_rest_projection_is_exact_and_least_norm():
    """The jerks are corrected onto an exact rest-to-rest end; the correction lies in the row
    space of the three end conditions (least norm) and is as small as the residual it removes."""
    from toptray.piecewise import JerkSegments
    from toptray.planners.optimal import exactly_at_rest

    rng = np.random.default_rng(3)
    h = rng.uniform(0.01, 0.2, 12)
    # a rest-to-rest chain to 0.4 m, then a solver-sized residual on its jerks
    j0 = exactly_at_rest(h, rng.normal(0.0, 50.0, 12), 0.4)
    noisy = j0 + rng.normal(0.0, 1e-6, 12)
    j = exactly_at_rest(h, noisy, 0.4)
    end = JerkSegments.from_jerks(h, j)
    assert abs(end.x[-1] - 0.4) < 1e-12 and abs(end.v[-1]) < 1e-12 and abs(end.a[-1]) < 1e-12
    dj = j - noisy
    rem = np.cumsum(h[::-1])[::-1] - h
    A = np.vstack([h**3 / 6 + h**2 * rem / 2 + h * rem**2 / 2, h**2 / 2 + h * rem, h])
    y = np.linalg.lstsq(A.T, dj, rcond=None)[0]
    assert np.allclose(A.T @ y, dj, atol=1e-12)  # in the row space: the least-norm correction
    assert np.max(np.abs(dj)) < 1e-4  # of the order of the residual (1e-6) over h^3


def _tilted_starts_fail(monkeypatch, spare=()):
    """Make every tilted start except those named in ``spare`` end as not converged."""
    import toptray.planners.optimal as opt_mod

    real = opt_mod._solve_from

    def solve_from(task, ocp, start, ref_traj, ref_info, tilt, *args, **kwargs):
        out = real(task, ocp, start, ref_traj, ref_info, tilt, *args, **kwargs)
        if out is not None and tilt and start not in spare:
            out[2][-1].update(success=False, status="Maximum_Iterations_Exceeded (forced by the test)")
        return out

    monkeypatch.setattr(opt_mod, "_solve_from", solve_from)
    return opt_mod


def test_level_tray_optimum_is_never_called_optimal_unconfirmed(monkeypatch):
    """The level-tray optimum is a KKT point of the problem with the tilt fixed, not of the
    tilted one: when neither the tilted starts nor its own re-solve with tilt converge, the plan
    is FEASIBLE (it passes the check) and says why, never OPTIMAL."""
    _tilted_starts_fail(monkeypatch)
    res = plan(paper_task(), "optimal", warm_start="scurve")
    assert res.status is Status.FEASIBLE and res.ok, res.message
    assert "level-tray optimum" in res.message and "NOT optimal" in res.message
    assert "the tilted problem from it did not converge (Maximum_Iterations_Exceeded" in res.message
    scurve = plan(paper_task(), "scurve")
    assert res.duration == pytest.approx(scurve.duration, rel=2e-3)  # issue 3's bar for the level-tray optimum


def test_a_level_tray_optimum_whose_tilted_re_solve_ends_slower_says_so():
    """Found by the release property profile (2026-12-24): a 1.9 cm line nearly straight up,
    a squat object (r = 46 mm, h = 1 cm). The tilted starts converge to plans slower than the
    S-curve, and the tilted problem solved from the level-tray optimum (the S-curve itself)
    converges to a slower plan too: the plan is the level-tray optimum, FEASIBLE, and its
    message says what happened (it said "did not converge (Solve_Succeeded)")."""
    task = Task(np.array([0.001319162868453407, 0.0011573025846637083, 0.018456432994678085]),
                Cylinder(0.04633767193585769, 0.010000000000000004, 0.1821302391414757, 1.0),
                Limits(velocity=0.6, acceleration=26.711146669557742, jerk=29933.530832599383,
                       angular_velocity=17.83859534277457, angular_acceleration=9.0, angular_jerk=11666.249970493616))
    res = plan(task, "optimal")
    assert res.status is Status.FEASIBLE and res.ok, res.message
    assert "no tilted start converged to a faster plan" in res.message
    assert "the tilted problem from it converged to a slower plan" in res.message
    assert res.duration == pytest.approx(plan(task, "scurve").duration, rel=2e-3)  # (the bar above)


def test_an_unconfirmed_level_tray_optimum_does_not_replace_a_converged_one_within_the_tolerance(monkeypatch):
    """On the near-vertical task the paper start converges within the tolerance above the
    S-curve; when the tilted re-solve of the (faster) level-tray optimum then fails, the plan
    is the converged optimum, still OPTIMAL, not the unconfirmed level-tray plan."""
    from toptray.planners.optimal import POLISH_START

    task = _near_vertical_task()
    _tilted_starts_fail(monkeypatch, spare=("paper",))
    res = plan(task, "optimal")
    assert res.status is Status.OPTIMAL, res.message
    attempts = [(r["start"], r.get("attempt")) for r in res.info["rounds"]]
    assert ("scurve", EXACT_START) in attempts and any(s == POLISH_START for s, _ in attempts)
    assert res.duration > plan(task, "scurve").duration  # the converged optimum, above the S-curve


def test_level_tray_optimum_is_polished_with_tilt(monkeypatch):
    """From the level-tray optimum the tilted problem still finds the tilted optimum (on the
    paper's experiment tilting pays 3.3 %, README), so a failed tilted start costs nothing.
    (The true-cruise plan: the free-middle re-solve would come after it.)"""
    from toptray.planners.optimal import POLISH_START

    _tilted_starts_fail(monkeypatch, spare=(POLISH_START,))
    res = plan(paper_task(), "optimal", warm_start="scurve", free_middle=False)
    assert res.status is Status.OPTIMAL, res.message
    assert res.info["rounds"][-1]["start"] == POLISH_START
    assert res.duration < plan(paper_task(), "paper").duration


def test_a_failed_try_of_a_start_is_followed_by_the_next_solver_in_order(monkeypatch):
    """Every try but the last made to stop after one iteration (IPOPT's own cap): the start is
    tried with each solver of ATTEMPTS in order, each failure is reported as such, the last
    (monotone barrier) converges and its plan is the optimum."""
    import toptray.ocp as ocp_mod
    import toptray.planners.optimal as opt_mod

    one = {"ipopt.max_iter": 1}
    names = list(ocp_mod.ATTEMPTS)
    # (a quasi-Newton try at its cap is otherwise polished from its last iterate, see the next test)
    monkeypatch.setattr(opt_mod, "CAP_STATUS", "not polished in this test")
    monkeypatch.setattr(ocp_mod, "ATTEMPTS", {k: {**v, **one} for k, v in ocp_mod.ATTEMPTS.items()})
    monkeypatch.setattr(ocp_mod, "ROBUST_OPTIONS", {**ocp_mod.ROBUST_OPTIONS, "ipopt.max_iter": 1000})
    monkeypatch.setattr(ocp_mod, "WARM_START_OPTIONS", {**ocp_mod.WARM_START_OPTIONS, "ipopt.max_iter": 1000})
    fresh = ocp_mod.TrayOCP(15, 2, "ipopt", tuple(one.items()))  # the exact-Hessian solver: one iteration
    monkeypatch.setattr(opt_mod, "get_ocp", lambda *args, **kwargs: fresh)
    # (the true-cruise plan: this NLP has one middle interval, the free-middle re-solve needs another)
    res = plan(paper_task(), "optimal", free_middle=False)
    assert res.status is Status.OPTIMAL, res.message
    tries = [r for r in res.info["rounds"] if r["attempt"] != "warm start"]
    assert [r["attempt"] for r in tries] == names
    assert [r["success"] for r in tries] == [False] * (len(names) - 1) + [True]
    assert all(r["status"] == "Maximum_Iterations_Exceeded" and r["iterations"] == 1 for r in tries[:-1])
    assert [r["hessian"] for r in tries] == ["limited-memory", "limited-memory", "exact", "exact"]
    assert tries[-1]["barrier"] == "monotone"
    # the same local optimum as the default solve of the paper's experiment, to the NLP's tolerance
    assert res.duration == pytest.approx(plan(paper_task(), "optimal", free_middle=False).duration, rel=1e-6)


def _paper_plan_with_quasi_newton_options(monkeypatch, extra: dict):
    """The paper's experiment planned with ``extra`` IPOPT options in the quasi-Newton tries (a
    fresh NLP, so that the cached one keeps the defaults)."""
    import toptray.ocp as ocp_mod
    import toptray.planners.optimal as opt_mod

    monkeypatch.setattr(ocp_mod, "ATTEMPTS", {k: ({**v, **extra} if k.startswith("quasi-newton") else v)
                                             for k, v in ocp_mod.ATTEMPTS.items()})
    fresh = ocp_mod.TrayOCP(15, 2, "ipopt")
    monkeypatch.setattr(opt_mod, "get_ocp", lambda *args, **kwargs: fresh)
    return plan(paper_task(), "optimal", free_middle=False)  # (the true-cruise NLP only)


def test_leaving_out_the_parameter_multipliers_leaves_the_plan_the_same(monkeypatch):
    """toptray.ocp.NO_PARAMETER_MULTIPLIERS turns off CasADi's multipliers of the parameters
    (which nothing uses) so that CasADi need not derive the Lagrangian's gradient: the
    reference is the same NLP with CasADi's defaults for them (an NLP built with the two options
    reset), on the paper's experiment: every round's iterations and the 1 kHz samples bit for
    bit, since the options change no iterate."""
    import toptray.ocp as ocp_mod
    import toptray.planners.optimal as opt_mod

    assert set(ocp_mod.NO_PARAMETER_MULTIPLIERS) == {"calc_lam_p", "no_nlp_grad"}
    ours = plan(paper_task(), "optimal")
    shapes = {}

    def with_defaults(N, interior, solver, options, derivatives, middle=1, linear_solver="auto"):
        if middle not in shapes:
            # (CasADi's evaluation: the compiled stage functions have no derivatives to give those multipliers)
            shapes[middle] = ocp_mod.TrayOCP(N, interior, solver, (("calc_lam_p", True), ("no_nlp_grad", False)),
                                             "sx", middle, linear_solver)
        return shapes[middle]

    monkeypatch.setattr(opt_mod, "get_ocp", with_defaults)
    ref = plan(paper_task(), "optimal")
    assert set(shapes) == {1, opt_mod.FREE_MIDDLE_INTERVALS}  # (both NLPs were the reference's)
    assert [r["iterations"] for r in ours.info["rounds"]] == [r["iterations"] for r in ref.info["rounds"]]
    a, b = ours.trajectory.sample_1khz(), ref.trajectory.sample_1khz()
    for name in ("t", "position", "velocity", "acceleration", "quaternion", "alpha"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_a_quasi_newton_try_at_its_cap_is_finished_by_the_exact_hessian(monkeypatch):
    """A quasi-Newton try stopped at its iteration cap (made 10 here) is finished from its last
    iterate by the exact-Hessian warm start before any other try is made; the plan is optimal
    and beats the paper plan, as the default one does."""
    import toptray.planners.optimal as opt_mod

    res = _paper_plan_with_quasi_newton_options(monkeypatch, {"ipopt.max_iter": 10})
    assert res.status is Status.OPTIMAL, res.message
    first, polish = res.info["rounds"][:2]
    assert first["attempt"] == "quasi-newton" and first["status"] == opt_mod.CAP_STATUS and first["iterations"] == 10
    assert polish["attempt"] == opt_mod.STALL_POLISH and polish["hessian"] == "exact" and polish["success"]
    assert all(r["attempt"] in (opt_mod.STALL_POLISH, "warm start") for r in res.info["rounds"][1:])
    assert res.duration < plan(paper_task(), "paper").duration


def test_an_optimum_behind_a_paper_plan_that_beats_the_s_curve_is_followed_by_the_s_curve_start():
    """Found by the release property profile (test_looser_limit_never_slower): from the paper
    start this 2 mm x 11 mm object's optimum was 0.07 % behind the paper plan (inside
    NEVER_SLOWER_TOL, so it was returned) and 0.77 % behind the optimum of the same task with
    a tighter, non-binding angular-velocity limit. The tilted S-curve start is now solved too,
    and its faster optimum kept."""
    task = Task(np.array([0.39913929332848935, 0.9560087401638053, -1.4650060232640227]),
                Cylinder(0.0021495907137353554, 0.011317897240899634, 0.00044359938757775367, 0.9999999999999998),
                Limits(velocity=1.943449926973344, acceleration=13.0, jerk=35355.582416826845,
                       angular_velocity=46.02688838086556, angular_acceleration=74.73052468680507,
                       angular_jerk=19434.499269733442))
    paper, scurve = plan(task, "paper").duration, plan(task, "scurve").duration
    assert paper < scurve  # tilting pays
    # (with MUMPS, as found: toptray's LDLT, the default linear solver since, finds a faster
    # optimum from the paper start, so the S-curve start is not needed there)
    res = plan(task, "optimal", linear_solver="mumps")
    assert res.status is Status.OPTIMAL, res.message
    starts = [(r["start"], r["tilt"]) for r in res.info["rounds"]]
    assert starts[0] == ("paper", True) and ("scurve", True) in starts
    assert res.duration < paper


def _line_at(elevation_deg, distance=0.4):
    e = np.radians(elevation_deg)
    return np.array([distance * np.cos(e), 0.0, distance * np.sin(e)])


@pytest.mark.parametrize("elevation, steep", [(0.0, False), (54.9, False), (55.0, True), (-55.0, True), (83.9, True),
                                              (-83.9, True), (84.0, False), (-84.0, False), (90.0, False)])
def test_steep_lines_are_those_in_the_range(elevation, steep):
    assert STEEP_LINES == (55.0, 84.0)
    assert steep_line(Task(_line_at(elevation), Cylinder(0.008, 0.2))) is steep


def test_a_steep_line_keeps_the_faster_of_the_paper_and_the_cold_start():
    """Measured for STEEP_LINES: on a 0.4 m line 80 deg downwards the paper start's optimum of a
    9 mm x 0.2 m cylinder (0.779 s) was 4.6 % slower than the cold start's (0.744 s). The
    default plan now solves both; its cold start is the same solve from the same guess as
    ``warm_start="cold"``, so the durations agree to rounding (1e-9 relative)."""
    task = Task(_line_at(-80.0), Cylinder(0.009, 0.2))
    res, cold = plan(task, "optimal"), plan(task, "optimal", warm_start="cold")
    assert res.status is Status.OPTIMAL and cold.status is Status.OPTIMAL
    starts = [r["start"] for r in res.info["rounds"]]
    assert starts[0] == "paper" and "cold" in starts
    assert res.duration <= cold.duration * (1 + 1e-9)
    assert res.info["warm_start"] == "paper"


def test_a_line_that_is_not_steep_has_no_cold_start():
    res = plan(paper_task(), "optimal")
    assert not steep_line(paper_task())
    assert "cold" not in {r["start"] for r in res.info["rounds"]}


def test_without_the_level_start_a_slower_tilted_optimum_is_kept():
    """``level_start=False`` (the robot's warm-start re-plans): when the tilted starts' optimum is
    slower than the analytic plans, the level-tray start and its polish are not solved, and the
    converged tilted optimum is the result. The task: 0.3 m sideways at N = 6 with every limit slowed
    down by s = 1.5 (v / s, a / s^2, j / s^3), where the tilted optimum is 0.1 % behind the
    S-curve, so that by default the level-tray start is solved too."""
    from dataclasses import replace

    from toptray.planners.optimal import POLISH_START, plan_optimal

    task = Task(np.array([0.0, 0.3, 0.0]), Cylinder(0.008, 0.2))
    lim, s = task.limits, 1.5
    task = task.replace(limits=replace(lim, velocity=lim.velocity / s, angular_velocity=lim.angular_velocity / s,
                                       acceleration=lim.acceleration / s**2,
                                       angular_acceleration=lim.angular_acceleration / s**2,
                                       jerk=lim.jerk / s**3, angular_jerk=lim.angular_jerk / s**3))

    def starts(info):
        return {(r["start"], r["tilt"]) for r in info["rounds"]}

    full, full_info = plan_optimal(task, N=6, refine=False, steep_cold_start=False)
    tilted, tilted_info = plan_optimal(task, N=6, refine=False, steep_cold_start=False, level_start=False)
    level = {("scurve", False), (POLISH_START, True)}
    assert level <= starts(full_info), "the task no longer needs the level start: pick another"
    assert not level & starts(tilted_info)
    assert tilted_info["rounds"][-1]["success"] and tilted_info["iterations"] < full_info["iterations"]
    # the level start can only make the default plan faster
    assert full.duration <= tilted.duration * (1 + 1e-12)


def test_the_stagewise_hessian_equals_casadis_hessian_of_the_whole_nlp():
    """IPOPT gets the tray-level NLP's Lagrangian Hessian assembled from the stage functions
    (toptray.stagewise); the reference is CasADi's own Hessian of the whole NLP (an IPOPT
    solver built from the same NLP without it), at seeded random points with multipliers of
    both signs and an objective factor != 1: the same entries to rounding, relative to the
    largest (they span many decades at random points; measured: bit for bit)."""
    import casadi as ca

    from toptray.ocp import TrayOCP

    mine = TrayOCP(4, 2)
    ref = ca.nlpsol("reference", "ipopt", mine._nlp, {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
    rng = np.random.default_rng(11)
    for _ in range(3):
        w, p = rng.normal(size=mine.nw), rng.uniform(0.1, 1.0, size=mine._nlp["p"].shape[0])
        lam_f, lam_g = rng.uniform(0.1, 2.0), rng.normal(size=mine.ng)
        H, H0 = (s.get_function("nlp_hess_l")(w, p, lam_f, lam_g).full() for s in (mine.solver, ref))
        assert np.max(np.abs(np.triu(H) - np.triu(H0))) <= 1e-13 * np.max(np.abs(H0))
        assert np.max(np.abs(H0)) > 0.0


def test_a_stalled_quasi_newton_try_is_finished_by_the_exact_hessian(monkeypatch):
    """A quasi-Newton try that ends at IPOPT's acceptable level (a stall, made to happen here
    by loose acceptable criteria) is reported as not converged and finished from where it
    stopped by the exact-Hessian warm start, which reaches the full tolerance: the plan is the
    same optimum as the default solve of the paper's experiment."""
    import toptray.planners.optimal as opt_mod

    loose = {"ipopt.acceptable_tol": 1e-1, "ipopt.acceptable_iter": 1, "ipopt.acceptable_constr_viol_tol": 1e-2,
             "ipopt.acceptable_compl_inf_tol": 1e-2, "ipopt.acceptable_obj_change_tol": 1e20}
    res = _paper_plan_with_quasi_newton_options(monkeypatch, loose)
    assert res.status is Status.OPTIMAL, res.message
    first, polish = res.info["rounds"][:2]
    assert first["attempt"] == "quasi-newton" and first["status"] == "Solved_To_Acceptable_Level"
    assert not first["success"]
    assert polish["attempt"] == opt_mod.STALL_POLISH and polish["hessian"] == "exact"
    assert polish["status"] == "Solve_Succeeded" and polish["success"]
    monkeypatch.undo()
    # the same local optimum as the default solve, to the NLP's tolerance (1e-9) and the jerk
    # regularization's O(REG) = 1e-9 relative shift: 1e-6 leaves room, another optimum differs by 1e-4 or more
    assert res.duration == pytest.approx(plan(paper_task(), "optimal", free_middle=False).duration, rel=1e-6)


def test_a_solve_stopped_at_the_acceptable_level_is_not_converged():
    """IPOPT's acceptable status is a success for CasADi, not for toptray: IPOPT also returns it
    when a step computation fails at a point within its acceptable tolerances, so it says nothing
    about the stated ones. Loose acceptable criteria make the exact-Hessian solve stop there
    after one iteration; the raw solution is not converged, and the same solve without them is."""
    from toptray.ocp import ACCEPTABLE_STATUS, TrayOCP, converged
    from toptray.planners.optimal import _cold_guess

    assert converged({"success": True, "return_status": "Solve_Succeeded"})
    assert not converged({"success": True, "return_status": ACCEPTABLE_STATUS})
    task = paper_task()
    loose = (("ipopt.acceptable_iter", 1), ("ipopt.acceptable_tol", 1e3), ("ipopt.acceptable_constr_viol_tol", 1e3),
             ("ipopt.acceptable_compl_inf_tol", 1e3), ("ipopt.acceptable_obj_change_tol", 1e20))
    for options, status in ((loose, ACCEPTABLE_STATUS), ((), "Solve_Succeeded")):
        ocp = TrayOCP(6, 2, "ipopt", options)
        X0, U0 = _cold_guess(ocp, task)
        params = ocp.params(task, task.margin, task.limits, h_ref=task.distance / task.limits.velocity / 6)
        lbx, ubx = ocp.bounds(task, task.limits)
        sol = ocp.solve(params, lbx, ubx, ocp.pack(X0, U0), attempt="newton")
        assert sol.return_status == status
        assert sol.success is (status == "Solve_Succeeded")



def test_a_solve_rejected_before_its_first_iteration_reports_none():
    """IPOPT rejects a linear solver it cannot load (HSL's MA27, which CasADi's wheel lacks) when
    the solve starts, before iterating; CasADi's ``iter_count`` is then not set (garbage such as
    10878976). The raw solution says 0 iterations and not converged."""
    from toptray.ocp import NOT_STARTED_STATUSES, TrayOCP
    from toptray.planners.optimal import _cold_guess

    task = paper_task()
    ocp = TrayOCP(6, 2, "ipopt", (("ipopt.linear_solver", "ma27"), ("ipopt.hsllib", "/nonexistent/libhsl.so")))
    X0, U0 = _cold_guess(ocp, task)
    params = ocp.params(task, task.margin, task.limits, h_ref=task.distance / task.limits.velocity / 6)
    lbx, ubx = ocp.bounds(task, task.limits)
    sol = ocp.solve(params, lbx, ubx, ocp.pack(X0, U0), attempt="newton")
    assert sol.return_status in NOT_STARTED_STATUSES
    assert sol.iterations == 0 and not sol.success

def _squat_low_friction_task():
    """Found by the property suite (rounded): a squat (h = 20 mm), low-friction cylinder on a
    1 m line 23 deg downwards, where tilting shortens the S-curve by about a third."""
    from toptray import Cylinder, Limits, Task

    return Task(np.array([-0.912117, -0.114189, -0.393706]), Cylinder(0.004431, 0.02043, friction=0.0635),
                Limits(3.3, 1.75, 6.5e3, 13, 7.88, 8.33e3))


def test_a_mesh_too_coarse_for_the_analytic_plan_is_refined():
    """On this task every start converges at N = 15 to an optimum slower than the `paper` plan
    (a tilting motion the 15-interval phases cannot follow): with the mesh pinned the plan says
    so (FAILED, never an analytic plan passed off as optimal); by default the plan is made again
    on N = 30, where the optimum beats the `paper` plan, and the result says which mesh it is on."""
    task = _squat_low_friction_task()
    bar = min(plan(task, "paper").duration, plan(task, "scurve").duration)
    # (the true-cruise plans: freed, the middle lets the N = 15 optimum beat the paper plan too)
    pinned = plan(task, "optimal", refine=False, free_middle=False)
    assert pinned.status is Status.FAILED and "slower than the analytic plan" in pinned.message
    assert pinned.duration > bar
    res = plan(task, "optimal", free_middle=False)
    assert res.status is Status.OPTIMAL, res.message
    assert res.duration < bar and res.check.passed
    assert res.info["mesh_refined"]["from_N"] == 15 and res.info["mesh_refined"]["to_N"] == 30
    # the same plan made again (deterministic): round-off only
    assert res.info["mesh_refined"]["from_duration"] == pytest.approx(pinned.duration, rel=1e-12)
    assert res.info["mesh_intervals"] == get_ocp(30).K
    # every solve of both meshes is listed, each with its mesh; the iterations add up
    assert {r["N"] for r in res.info["rounds"]} == {15, 30}
    assert res.info["iterations"] == sum(r["iterations"] for r in res.info["rounds"])
    assert res.info["rounds"][-1]["N"] == 30 and res.info["rounds"][-1]["success"]


def test_a_refinement_that_does_not_help_keeps_the_failure_and_says_so(monkeypatch):
    """With the bar made unreachable (every optimum counts as slower), the plan is refined once,
    the refined plan is not returned, and the FAILED result lists both meshes' solves and says
    what the finer mesh gave."""
    import toptray.planners.optimal as opt_mod

    monkeypatch.setattr(opt_mod, "NEVER_SLOWER_TOL", -0.5)
    res = plan(paper_task(), "optimal", free_middle=False)  # (the true-cruise NLP, get_ocp(15))
    assert res.status is Status.FAILED
    assert "on a mesh twice as fine (N = 30) the plan" in res.message and "not faster" in res.message
    assert "mesh_refined" not in res.info and res.info["mesh_intervals"] == get_ocp(15).K
    assert {r["N"] for r in res.info["rounds"]} == {15, 30}
    assert res.info["iterations"] == sum(r["iterations"] for r in res.info["rounds"])


@pytest.mark.slow
def test_a_hard_start_found_by_the_property_suite_converges():
    """Found by the property suite (rounded here): a 1 m line 83 deg downwards, r = 1 mm,
    h = 0.24 m, v_max 0.06 m/s. With the exact Hessian IPOPT's adaptive barrier update stopped at
    its iteration cap from every start (the monotone update then converged in 181 iterations);
    limited-memory BFGS converges first (measured: 53 iterations). Either way the plan is an
    optimum that tilts and beats the S-curve."""
    from toptray import Cylinder, Limits, Task

    task = Task(np.array([0.124515, 0.001245, -0.992217]), Cylinder(0.001, 0.2355, friction=1.0),
                Limits(0.06, 40.0, 1.18e4, 10.8, 9.0, 6e3), margin=0.134)
    res = plan(task, "optimal")
    assert res.status is Status.OPTIMAL, res.message
    assert res.info["converged"]
    assert res.duration < plan(task, "scurve").duration


def test_every_round_gives_the_limits_it_was_solved_with():
    """info["rounds"]: the first round is solved with the task's own limits, a tightening round
    with limits no looser than those of the round before (the 1 kHz check only tightens)."""
    from dataclasses import asdict

    task = paper_task()
    res = plan(task, "optimal")
    rounds = res.info["rounds"]
    assert rounds[0]["limits"] == asdict(task.limits)
    for before, after in zip(rounds, rounds[1:]):
        if after["start"] == before["start"] and after["tilt"] == before["tilt"]:
            assert all(after["limits"][k] <= before["limits"][k] for k in before["limits"])


def test_the_middle_cut_into_intervals_is_the_same_trajectory():
    """split_middle maps a vector of the one-middle-interval NLP onto the NLP with
    FREE_MIDDLE_INTERVALS equal middle intervals: on a random trajectory (random jerks and
    interval lengths, states integrated here with the cubic of constant jerk) the split vector
    has no collocation gaps, its middle intervals are equal, and the progress, lean and roll it
    encodes are the same functions of time at 1000 points. The tolerances are rounding: states
    of size <= 1 summed over 40 intervals (1e-12)."""
    from toptray.piecewise import JerkSegments
    from toptray.ocp import split_middle
    from toptray.planners.optimal import FREE_MIDDLE_INTERVALS

    ocp, ocp_split = get_ocp(6), get_ocp(6, middle=FREE_MIDDLE_INTERVALS)
    rng = np.random.default_rng(7)
    h = rng.uniform(0.01, 0.1, ocp.K)
    jerks = rng.uniform(-1.0, 1.0, (ocp.K, 3))
    X = np.zeros((ocp.K + 1, NX + 1))
    for k in range(ocp.K):
        for c in range(3):
            p, v, a = X[k, 3 * c: 3 * c + 3]
            j, d = jerks[k, c], h[k]
            X[k + 1, 3 * c: 3 * c + 3] = (p + v * d + a * d ** 2 / 2 + j * d ** 3 / 6, v + a * d + j * d ** 2 / 2, a + j * d)
    X[:-1, NX], X[-1, NX] = h, h[-1]
    U = np.column_stack([jerks, np.append(np.diff(h), 0.0)])
    assert ocp.gap_residual(X, U) < 1e-12
    w = split_middle(ocp, ocp_split, ocp.pack(X, U))
    Xs, Us = w[ocp_split._xi], w[ocp_split._ui]
    assert ocp_split.gap_residual(Xs, Us) < 1e-12
    middle = [k for k, b in enumerate(ocp_split.blocks) if b == "cruise"]
    c = ocp.blocks.index("cruise")
    assert len(middle) == FREE_MIDDLE_INTERVALS
    np.testing.assert_allclose(Xs[middle, NX], h[c] / FREE_MIDDLE_INTERVALS, rtol=1e-14)
    # every interval's length is its node's h, and h_{k+1} = h_k + dh_k
    np.testing.assert_allclose(Xs[1:-1, NX], Xs[:-2, NX] + Us[:-1, 3], atol=1e-15)
    t = np.linspace(0.0, h.sum(), 1000)
    for c in range(3):
        one = JerkSegments.from_jerks(h, jerks[:, c])
        cut = JerkSegments.from_jerks(Xs[:-1, NX], Us[:, c])
        for order in range(3):
            np.testing.assert_allclose(cut.evaluate(t, order), one.evaluate(t, order), rtol=0, atol=1e-12)


def test_free_middle_bounds_differ_only_in_the_middle():
    """The true cruise fixes the middle intervals' jerks to 0 and the rates at the start of the
    first to 0; free_middle bounds them by the limits like every other interval's; nothing else
    differs."""
    task = paper_task()
    ocp = get_ocp(6, middle=3)
    lim = task.limits
    true_lo, true_hi = ocp.bounds(task, lim)
    free_lo, free_hi = ocp.bounds(task, lim, free_middle=True)
    middle = [k for k, b in enumerate(ocp.blocks) if b == "cruise"]
    jerk_idx = np.concatenate([ocp._ui[k][:3] for k in middle])
    rate_idx = ocp._xi[middle[0]][[2, 4, 5, 7, 8]]
    assert np.all(true_lo[jerk_idx] == 0) and np.all(true_hi[jerk_idx] == 0)
    assert np.all(true_lo[rate_idx] == 0) and np.all(true_hi[rate_idx] == 0)
    jr = lim.angular_jerk
    for k in middle:
        np.testing.assert_array_equal(free_hi[ocp._ui[k][:3]], [lim.jerk, jr, jr])
    np.testing.assert_array_equal(free_hi[rate_idx], [lim.acceleration, lim.angular_velocity, lim.angular_acceleration,
                                                      lim.angular_velocity, lim.angular_acceleration])
    changed = np.flatnonzero((true_lo != free_lo) | (true_hi != free_hi))
    assert set(changed) == set(jerk_idx) | set(rate_idx)


def test_the_free_middle_plan_need_not_stop_the_tray_turning_and_is_faster():
    """The restriction the free middle removes, seen on the trajectories: the true-cruise plan of
    the 0.2 m line passes through a state with zero acceleration and zero tilt rates (the start
    of its cruise), the free-middle plan never comes near one, and is faster. On a grid of 4 us,
    max(|s''|/a_max, |phi'|/w_max, |phi''|/alpha_max) moves by at most 4e-6 s times
    max(j_max/a_max, alpha_max/w_max, jr_max/alpha_max) = 2.7e-3 between neighbours: the true
    cruise must come within that, the free plan must stay 20 times further. The free plan's
    record names the true-cruise duration it improved on: the plan made with free_middle=False
    (deterministic, rounding only)."""
    task = Task(np.array([0.2, 0.0, 0.0]), Cylinder(0.008, 0.2))
    lim = task.limits
    true = plan(task, "optimal", free_middle=False)
    free = plan(task, "optimal")
    assert true.status is Status.OPTIMAL and free.status is Status.OPTIMAL and free.check.passed
    assert true.info["middle"] == {"free": False}
    assert free.info["middle"]["free"] is True
    assert free.info["middle"]["true_cruise_duration"] == pytest.approx(true.duration, rel=1e-12)
    assert free.duration < true.duration
    assert any(r["start"] == "free middle" for r in free.info["rounds"])
    assert not any(r["start"] == "free middle" for r in true.info["rounds"])
    step = 4e-6
    bound = step * max(lim.jerk / lim.acceleration, lim.angular_acceleration / lim.angular_velocity,
                       lim.angular_jerk / lim.angular_acceleration)

    def nearest_rest(traj):
        t = np.arange(0.01, traj.duration - 0.01, step)  # (the ends are at rest)
        return np.min(np.maximum.reduce([np.abs(traj.progress.evaluate(t, 2)) / lim.acceleration,
                                         np.abs(traj.lean.evaluate(t, 1)) / lim.angular_velocity,
                                         np.abs(traj.lean.evaluate(t, 2)) / lim.angular_acceleration]))

    assert nearest_rest(true.trajectory) <= bound
    assert nearest_rest(free.trajectory) > 20 * bound


def test_a_free_middle_solve_that_fails_keeps_the_true_cruise_optimum_and_says_why(monkeypatch):
    """Every solve of the free-middle NLP made to report failure: the plan is the true-cruise
    optimum (the same as with free_middle=False, rounding only), still optimal, its record
    names the failure, and the failed rounds are listed and counted."""
    from dataclasses import replace

    import toptray.ocp as ocp_mod

    real = ocp_mod.TrayOCP.solve

    def failing(self, *args, **kwargs):
        sol = real(self, *args, **kwargs)
        return replace(sol, success=False, return_status="Forced_Failure") if self.middle > 1 else sol

    monkeypatch.setattr(ocp_mod.TrayOCP, "solve", failing)
    res = plan(paper_task(), "optimal")
    monkeypatch.undo()
    assert res.status is Status.OPTIMAL and res.check.passed
    mid = res.info["middle"]
    assert mid["free"] is False and "did not converge (Forced_Failure)" in mid["note"]
    assert res.duration == pytest.approx(plan(paper_task(), "optimal", free_middle=False).duration, rel=1e-12)
    assert mid["true_cruise_duration"] == res.duration
    free = [r for r in res.info["rounds"] if r["start"] == "free middle"]
    assert free and not any(r["success"] for r in free)
    assert res.info["iterations"] == sum(r["iterations"] for r in res.info["rounds"])
    assert res.info["mesh_intervals"] == get_ocp(DEFAULT_N).K  # (the true-cruise NLP's)


def test_the_free_middle_re_solve_tries_the_exact_hessian_first_then_quasi_newton(monkeypatch):
    """The free-middle re-solve's first try (FREE_MIDDLE_FIRST_TRY, the exact Hessian) made to
    stop after one iteration: its round says so (exact Hessian, monotone barrier, not a
    success), "quasi-newton-near" follows from the same start and the free middle converges (from
    there, or from its stall polished by the exact-Hessian warm start), and the plan is the
    free-middle optimum, faster than the true cruise and verified. On the paper's experiment
    itself the first try converges (the measurement that chose it, toptray.ocp.NEAR_ATTEMPTS)."""
    import toptray.ocp as ocp_mod
    import toptray.planners.optimal as opt_mod

    default = plan(paper_task(), "optimal")
    free = [r for r in default.info["rounds"] if r["start"] == opt_mod.FREE_MIDDLE_START]
    assert free[0]["attempt"] == opt_mod.FREE_MIDDLE_FIRST_TRY == "newton-near" and free[0]["success"]
    assert free[0]["hessian"] == "exact" and free[0]["barrier"] == "monotone"
    # (toptray.ocp.PREDICTED_INERTIA_TRIES: that try only, with toptray's LDLT)
    ldl = default.info["linear_solver"] == "ldl"
    assert [r.get("inertia") for r in default.info["rounds"]] == [
        "predicted" if (ldl and r is free[0]) else None for r in default.info["rounds"]]

    first = opt_mod.FREE_MIDDLE_FIRST_TRY
    monkeypatch.setitem(ocp_mod.NEAR_ATTEMPTS, first, {**ocp_mod.NEAR_ATTEMPTS[first], "ipopt.max_iter": 1})
    get_ocp.cache_clear()  # (NLPs whose tries were built with the real options)
    try:
        res = plan(paper_task(), "optimal")
    finally:
        monkeypatch.undo()
        get_ocp.cache_clear()
    assert res.status is Status.OPTIMAL and res.check.passed
    free = [r for r in res.info["rounds"] if r["start"] == opt_mod.FREE_MIDDLE_START]
    assert free[0]["attempt"] == first and not free[0]["success"] and free[0]["iterations"] == 1
    assert free[1]["attempt"] == ocp_mod.NEAR_FALLBACK[first] == "quasi-newton-near"
    assert free[1]["hessian"] == "limited-memory"
    assert free[1]["success"] or (free[1]["status"] == ocp_mod.ACCEPTABLE_STATUS
                                  and free[2]["attempt"] == opt_mod.STALL_POLISH and free[2]["success"])
    assert free[-1]["success"]
    assert res.info["middle"]["free"] is True and res.duration < res.info["middle"]["true_cruise_duration"]
