"""Robot-level plans of the Panda: the CLI contract with --robot, checks at 1 kHz, failures."""

import json
import re

import numpy as np
import pytest

from toptray import cli, plan
from toptray.check import read_csv
from toptray.model import Cylinder, Task, paper_task
from toptray.robot.trajectory import ROBOT_CSV_COLUMNS

#: the NLP is non-convex and the robot and tray-level meshes differ (the robot's cruise has
#: four intervals, the tray-level one is a single constant-velocity interval), so a robot plan
#: may be shorter than the tray-level optimum of the same N by a mesh effect; measured up to
#: 0.1 % (0.3 m sideways). 0.5 % bounds it.
MESH_TOL = 5e-3


def run(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_paper_experiment_robot_plan_passes_both_checks_and_is_not_faster(tmp_path, capsys):
    out_csv = tmp_path / "robot.csv"
    code, out, err = run(["plan", "--robot", "panda", "--json", "--out", str(out_csv)], capsys)
    assert code == 0, err
    obj = json.loads(out)
    assert obj["status"] == "optimal" and obj["check_passed"]
    info, m = obj["info"], obj["metrics"]
    assert obj["duration"] >= info["tray_level_duration"] * (1 - MESH_TOL)
    from toptray.planners.robot_optimal import ROBOT_TIME_LIMIT

    assert info["time_limit"] == ROBOT_TIME_LIMIT and not info["time_limit_reached"]
    from toptray.planners.robot_optimal import STRETCH_MAX

    # a time stretch that replaced a tightening round is small and said (1.0 where none did)
    assert 1.0 <= info["time_scale"] <= 1.0 + STRETCH_MAX
    # the NLP's residuals per constraint, as for tray-level plans: within IPOPT's constr_viol_tol
    # (1e-9) and its relaxation of the bounds (bound_relax_factor 1e-8, bounds of order 1)
    assert info["converged"] is True
    res = info["nlp_residuals"]
    assert {"dynamics_scaled", "tipping", "torque", "torque_rate", "joint_velocity", "end_position"} <= res.keys()
    assert max(res.values()) <= 1e-8, res
    # the robot's own limits hold on the 1 kHz samples (finite differences of q: 1 % / 5 %)
    for k in ("velocity", "acceleration", "torque"):
        assert m[f"max_joint_{k}_ratio_all"] <= 1.01
    for k in ("jerk", "torque_rate"):
        assert m[f"max_joint_{k}_ratio_all"] <= 1.05
    assert m["line_deviation"] < 1e-4
    # CSV: the foundation columns, then q1..q7 and tau1..tau7; Cartesian columns = FK of q
    with open(out_csv) as f:
        assert f.readline().strip().split(",") == ROBOT_CSV_COLUMNS
    cols = read_csv(out_csv)
    import pinocchio as pin

    from toptray.robot.panda import load_panda

    rob = load_panda(paper_task().body)
    data = rob.model.createData()
    for i in (0, len(cols["t"]) // 2, len(cols["t"]) - 1):
        q = np.array([cols[f"q{j}"][i] for j in range(1, 8)])
        pin.framesForwardKinematics(rob.model, data, q)
        # the Cartesian columns are the forward kinematics of the q columns (15 digits): round-off only
        assert np.allclose(data.oMf[rob.tray_frame].translation, [cols["x"][i], cols["y"][i], cols["z"][i]], atol=1e-12)
    assert np.allclose([cols[f"q{j}"][0] for j in range(1, 8)], info["start_q"], atol=1e-14)
    # the file passes the independent CSV check with the joint columns
    code, out, err = run(["check", str(out_csv), "--robot", "panda", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["passed"]


@pytest.mark.slow
@pytest.mark.parametrize("delta", [(0.0, 0.3, 0.0), (0.3, 0.0, -0.2)])
def test_robot_plans_on_other_lines(delta):
    res = plan(Task(np.array(delta), Cylinder(0.008, 0.2)), "optimal", robot="panda")
    assert res.ok and res.check.passed, res.message
    assert res.duration >= res.info["tray_level_duration"] * (1 - MESH_TOL)


def test_unreachable_line_exit_3_with_the_place(tmp_path, capsys):
    out_csv = tmp_path / "x.csv"
    code, out, err = run(["plan", "--robot", "panda", "--delta", "1.5", "0", "0", "--out", str(out_csv)], capsys)
    assert code == 3
    assert "not reachable" in err and "leaves the workspace at" in err
    assert not out_csv.exists()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--robot", "panda", "--method", "paper"], "--robot needs --method optimal"),
        (["--start-q", "0", "0", "0", "-1", "0", "1", "0"], "apply to --robot"),
        (["--robot", "panda", "--start-q", "0", "0", "0", "0", "0", "1", "0"], "q4 = 0.0000"),
        (["--robot", "panda", "--start-q", "0", "0", "0", "-1.5", "0", "1.5", "0.7"], "not level"),
        (["--robot", "panda", "--start", "0", "0", "0"], "--start does not apply"),
        (["--robot", "panda", "--true-cruise"], "--true-cruise applies to tray-level plans"),
        (["--robot", "kuka"], "invalid choice: 'kuka'"),
        (["--robot", "panda", "--tray-offset", "-0.1"], "tray offset must be in [0, 0.5] m, got -0.1"),
        (["--tray-offset", "0.05"], "--start-q and --tray-offset apply to --robot panda"),
    ],
)
def test_robot_bad_input_exit_2(args, needle, capsys):
    code, out, err = run(["plan", *args], capsys)
    assert code == 2
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.slow
def test_robot_plan_replayed_through_the_joints_gives_the_cartesian_verdict(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out_csv = tmp_path / "robot.csv"
    code, out, err = run(["plan", "--robot", "panda", "--margin", "0.1", "--verify", "--json", "--out", str(out_csv)], capsys)
    assert code == 0, err
    v = json.loads(out)["verify"]
    assert v["verdict"] == "upright" and v["cartesian"]["verdict"] == "upright"
    # the same file with a thinner object: tipped in both replays
    for extra in ([], ["--robot", "panda"]):
        code, out, err = run(["verify", str(out_csv), "--radius", "0.005", "--height", "0.2", "--json", *extra], capsys)
        assert code == 3 and json.loads(out)["verdict"] == "tipped"


def test_the_line_is_an_equality_at_every_node_but_the_start_and_the_ends_of_the_rest_ramps():
    """The robot NLP holds R on the line by equalities at the nodes, except at the fixed start
    (constant rows) and at the ends of the jerk ramps from and to rest, where they nearly repeat
    the fixed start and the final rows (toptray.robot.ocp.free_line_nodes); the interior points
    hold a band. The paper test above checks the line at 1 kHz."""
    from toptray.robot.ocp import INNER_LINE_BAND, NINNER, NXS, free_line_nodes, get_robot_ocp

    ocp = get_robot_ocp(0.05, 6, 2, 4, "ipopt")
    lbg, ubg = ocp.constraint_bounds(np.zeros(3))
    rows, node_rows = NXS + ocp.n_path, ocp.n_path - NINNER * ocp.interior
    assert set(free_line_nodes(ocp.K)) == {1, ocp.K - 1}
    for k in range(ocp.K):
        line = slice(k * rows + NXS, k * rows + NXS + 2)
        if k in (0, 1, ocp.K - 1):
            assert np.all(lbg[line] == -np.inf) and np.all(ubg[line] == np.inf), k
        else:
            assert np.all(lbg[line] == 0.0) and np.all(ubg[line] == 0.0), k
        for i in range(ocp.interior):
            inner = k * rows + NXS + node_rows + i * NINNER
            assert np.all(lbg[inner:inner + 2] == -INNER_LINE_BAND) and np.all(ubg[inner:inner + 2] == INNER_LINE_BAND)


def test_no_constraint_row_repeats_a_variable_bound():
    """A row that is a multiple of one variable with finite bounds repeats the bound: where that
    variable is at its limit (a joint at its velocity limit at a node), the two active
    constraints are linearly dependent and IPOPT's KKT system singular. The Jacobian at a seeded
    random point: no row has a single nonzero on a bounded, not fixed variable (its pattern does
    not depend on the point; a random point rules out values that vanish by chance)."""
    import casadi as ca

    from toptray.robot.ocp import NP, get_robot_ocp
    from toptray.robot.panda import load_panda, ready_configuration

    ocp = get_robot_ocp(0.05, 6, 2, 4, "ipopt")
    rng = np.random.default_rng(1)
    w, p = rng.uniform(-1.0, 1.0, ocp.nw), rng.uniform(0.1, 1.0, NP)
    jac = ca.Function("constraint_jacobian", [ocp._nlp["x"], ocp._nlp["p"]], [ca.jacobian(ocp._nlp["g"], ocp._nlp["x"])])
    J = ca.DM(jac(w, p))
    row, col = (np.array(v) for v in J.sparsity().get_triplet())
    nonzero = np.array(J.nonzeros()) != 0.0
    row, col = row[nonzero], col[nonzero]
    lbx, ubx = ocp.bounds(ready_configuration(load_panda(None, 0.05)), 0.1)
    bounded = (np.isfinite(lbx) | np.isfinite(ubx)) & (lbx < ubx)
    single = np.bincount(row, minlength=ocp.ng) == 1
    repeats = np.unique(row[single[row] & bounded[col]])
    assert repeats.size == 0, f"{repeats.size} rows repeat a bound, e.g. rows {repeats[:5].tolist()}"


def test_the_robot_warm_start_skips_the_cold_start_of_steep_lines(monkeypatch):
    """The tray-level plans of the robot's warm start are made without the steep-line cold start
    (robot_optimal.STEEP_COLD_START, measured on the robot map), on a steep line too."""
    import toptray.planners.robot_optimal as robot_optimal
    from toptray.planners.optimal import steep_line

    class Stop(Exception):
        pass

    seen = []

    def spy(task, **kwargs):
        seen.append(kwargs.get("steep_cold_start", True))
        raise Stop

    monkeypatch.setattr(robot_optimal, "plan_optimal", spy)
    task = Task(np.array([0.1, 0.0, 0.3]), Cylinder(0.008, 0.2))  # 72 deg up, in the robot map
    assert steep_line(task) and robot_optimal.STEEP_COLD_START is False
    with pytest.raises(Stop):
        plan(task, "optimal", robot="panda")
    assert seen == [False]


def test_the_robot_warm_start_replans_leave_out_the_level_start(monkeypatch):
    """The first tray-level plan of the robot's warm start (its duration is the tray-level
    optimum of ``info``) keeps the level-tray start; the re-plans with the scaled-down limits are
    guesses only and are made without it (robot_optimal.REPLAN_LEVEL_START)."""
    import toptray.planners.robot_optimal as robot_optimal

    seen = []
    plan_optimal = robot_optimal.plan_optimal

    def spy(task, **kwargs):
        seen.append(kwargs.get("level_start", True))
        return plan_optimal(task, **kwargs)

    monkeypatch.setattr(robot_optimal, "plan_optimal", spy)
    res = plan(paper_task(), "optimal", robot="panda", max_rounds=0)
    assert res.trajectory is not None and robot_optimal.REPLAN_LEVEL_START is False
    assert len(seen) >= 2 and seen[0] is True and set(seen[1:]) == {False}


def test_every_robot_interval_has_a_positive_lower_bound(monkeypatch):
    """Two nodes one interval apart that coincide (a zero-length interval) repeat each other's
    line equalities: every solve of a robot plan bounds every interval below by MIN_INTERVAL of
    its time unit h_ref, the other bounds as without it."""
    from toptray.planners.robot_optimal import MIN_INTERVAL
    from toptray.robot.ocp import RobotOCP

    seen = []
    solve = RobotOCP.solve

    def spy(self, params, lbx, ubx, *args, **kwargs):
        seen.append((self, params[-1], lbx))
        return solve(self, params, lbx, ubx, *args, **kwargs)

    monkeypatch.setattr(RobotOCP, "solve", spy)
    res = plan(paper_task(), "optimal", robot="panda", max_rounds=0)
    assert res.trajectory is not None and seen
    from dataclasses import asdict

    assert res.info["rounds"][0]["limits"] == asdict(paper_task().limits)  # (and each round names its limits)
    for ocp, h_ref, lbx in seen:
        h = ocp._xi[:, -1]
        assert MIN_INTERVAL > 0 and h_ref > 0 and np.allclose(lbx[h], MIN_INTERVAL * h_ref, rtol=1e-12, atol=0)
        plain, _ = ocp.bounds(np.array(res.info["start_q"]), np.inf)
        others = np.setdiff1d(np.arange(ocp.nw), h)
        assert np.all(plain[h] == 0.0) and np.array_equal(plain[others], lbx[others])
    # (IPOPT relaxes bounds by its bound_relax_factor, 1e-8 relative)
    assert res.trajectory.durations.min() >= MIN_INTERVAL * seen[-1][1] * (1 - 1e-7)


def test_exact_torque_rates_equal_differences_of_numeric_rnea():
    """toptray.robot.trajectory.torque_rates (RNEA derivatives along the joint velocity,
    acceleration and jerk) against central differences of numeric pinocchio.rnea along the
    same smooth joint motion: a step of 1e-6 s has a truncation error of order 1e-12 s^2 times
    the third derivative and a rounding error of 1e-16 |tau| / 1e-6 s, both far below 1e-6
    relative."""
    from math import factorial

    import pinocchio as pin

    from toptray.robot.panda import load_panda, ready_configuration
    from toptray.robot.trajectory import torque_rates

    rob = load_panda(paper_task().body)
    rng = np.random.default_rng(3)
    c = rng.uniform(-1.0, 1.0, (4, 7)) * np.array([[0.3], [0.8], [2.0], [5.0]])
    q0 = ready_configuration(rob)

    def state(t, k):  # k-th derivative of q0 + sum_i c_i t^(i+1) / (i+1)!
        q = sum(c[i] * t ** (i + 1 - k) / factorial(i + 1 - k) for i in range(4) if i + 1 >= k)
        return q + q0 if k == 0 else q

    ts = np.linspace(0.0, 0.5, 7)

    class Samples:
        t = ts
        q, dq, ddq, dddq = (np.array([state(t, k) for t in ts]) for k in range(4))

    exact = torque_rates(rob, Samples)
    data, dt = rob.model.createData(), 1e-6

    def tau(t):
        return pin.rnea(rob.model, data, state(t, 0), state(t, 1), state(t, 2))

    fd = np.array([(tau(t + dt) - tau(t - dt)) / (2 * dt) for t in ts])
    # central differences, dt = 1e-6 s: truncation dt^2 |d3 tau/dt3| / 6 and round-off eps |tau| / dt,
    # both below 1e-9 of the rates' scale; a missing term (M(q) j, the Coriolis rate) is O(1)
    np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(fd)))


def test_sampled_torque_rates_equal_the_exact_ones():
    """The samples' torque rates (dtau: central differences of numeric rnea over +-1e-6 s of the
    exact joint polynomials, which the planner's rounds check) against torque_rates (RNEA
    derivatives) on a random constant-jerk joint plan, at 1 kHz samples at least 1e-5 s from a
    node (across a node the difference mixes the jerks of both sides). Rounding of the
    difference is about 1e-16 |tau| / 1e-6 s ~ 1e-8 N m/s and truncation 1e-12 s^2 |d3 tau/dt3|,
    so 1e-6 N m/s (1e-9 of the Panda's 1000 N m/s limits) is a tolerance with a margin of 100."""
    from toptray.robot.panda import load_panda, ready_configuration
    from toptray.robot.trajectory import JointTrajectory, sample_times, torque_rates

    rob = load_panda(paper_task().body)
    rng = np.random.default_rng(5)
    durations = rng.uniform(0.05, 0.15, 8)
    traj = JointTrajectory(rob, ready_configuration(rob), durations, rng.uniform(-1.0, 1.0, (8, 7)) * rob.limits.jerk * 1e-3)
    t = sample_times(traj.duration)
    t = t[np.min(np.abs(t[:, None] - np.cumsum(durations)[None, :]), axis=1) > 1e-5]
    smp = traj.sample(t)
    exact = torque_rates(rob, smp)
    assert np.max(np.abs(exact)) > 1.0  # (rates of a real size: joint velocities up to 41 % of their limits)
    np.testing.assert_allclose(smp.dtau, exact, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_torque_rates_between_the_nodes_are_tightened():
    """The NLP bounds the torque rates at the start of every interval, and they jump at the
    nodes with the jerk: on this wide cylinder the first optimum exceeded joint 1's limit by 7 %
    at the end of an interval and the plan failed the independent check. The planner tightens
    the torque-rate bound by the exact rates' excess, and the plan passes."""
    res = plan(Task(np.array([0.2, 0.0, -0.3]), Cylinder(0.015, 0.3)), "optimal", robot="panda")
    assert res.status.value == "optimal" and res.check.passed, res.message
    assert res.info["torque_rate_scale"] < 1.0
    # the check's torque rates are differences of numeric torques (5 % tolerance, robot.check)
    assert res.check.metrics["max_joint_torque_rate_ratio_all"] <= 1.0 + 5e-2


@pytest.mark.slow
def test_a_bound_exceeded_again_is_tightened_harder_and_the_plan_passes():
    """A random task (seed 2, the 24th of 40): between the robot mesh's points the contact excess
    moved with every re-solve (1.0017, 1.0047, 1.0025, 1.0017, 1.0012 with the margin tightened
    by rho^1.2 each time), the five rounds ran out and the plan failed the check (angular
    acceleration 1.6e-6 over its limit). A bound exceeded again is now tightened with a doubled
    exponent (REPEAT_OVERSHOOT_FACTOR), and the plan passes within the rounds."""
    task = Task(np.array([-0.11587064, 0.54100495, -0.01270231]), Cylinder(0.01137995, 0.14100435))
    res = plan(task, "optimal", robot="panda")
    assert res.status.value == "optimal" and res.check.passed, res.message


def test_a_stretched_joint_plan_is_the_same_path_run_slower():
    """JointTrajectory.stretched(s) is q(t / s): at the time s t the same joint positions and, by
    the chain rule, the derivatives of order k divided by s^k; numeric Pinocchio's frame
    velocity and classical acceleration of the stretched samples are those of the original
    divided by s and s^2 (the path's FK is unchanged). Tolerance: round-off of the cubic
    chains (1e-12 of the values' scale)."""
    from toptray.robot.panda import load_panda, ready_configuration
    from toptray.robot.trajectory import JointTrajectory

    rng = np.random.default_rng(3)
    rob = load_panda(paper_task().body)
    durations = rng.uniform(0.05, 0.2, 6)
    traj = JointTrajectory(rob, ready_configuration(rob), durations, rng.uniform(-20, 20, (6, 7)))
    s = 1.3
    slow = traj.stretched(s)
    assert slow.duration == pytest.approx(s * traj.duration, rel=1e-15)
    t = np.linspace(0.0, traj.duration, 37)
    for k in range(4):
        scale = np.max(np.abs(traj.joint_state(t, k)))
        np.testing.assert_allclose(slow.joint_state(s * t, k), traj.joint_state(t, k) / s**k, rtol=0, atol=1e-12 * scale)
    a, b = traj.sample(t), slow.sample(s * t)
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=1e-12)
    for name, k in (("velocity", 1), ("omega", 1), ("acceleration", 2), ("alpha", 2)):
        ref = getattr(a, name) / s**k
        np.testing.assert_allclose(getattr(b, name), ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)), err_msg=name)


@pytest.mark.slow
def test_a_plan_ended_by_a_time_stretch_returns_the_stretched_plan_and_passes(monkeypatch):
    """On (0.3, 0, -0.2) m (r = 8 mm) the first tightening round leaves only a joint velocity
    over its limit (by 1.3e-4, measured): the planner stretches that solution in time instead of
    solving another round. The plan returned is that stretched trajectory (a spy on
    JointTrajectory.stretched), ``info["time_scale"]`` its factor, within STRETCH_MAX, and it
    passes the independent check. (Should a change of the NLP's rounding end this plan without
    a stretch, the first assertion says so: pick a line whose rounds end with one.)"""
    from toptray.planners.robot_optimal import STRETCH_MAX
    from toptray.robot.trajectory import JointTrajectory

    made = []
    real = JointTrajectory.stretched
    monkeypatch.setattr(JointTrajectory, "stretched", lambda self, s: made.append((s, real(self, s))) or made[-1][1])
    res = plan(Task(np.array([0.3, 0.0, -0.2]), Cylinder(0.008, 0.2)), "optimal", robot="panda")
    assert made, "no round of this plan ended with a stretch"
    s, stretched = made[-1]
    assert res.trajectory is stretched and res.info["time_scale"] == s and 1.0 < s <= 1.0 + STRETCH_MAX
    assert res.status.value == "optimal" and res.check.passed, res.message


def test_a_stretch_replaces_a_round_only_where_it_lowers_every_excess():
    """stretch_for: the smallest s with rho / s^k <= 1 for every exceeded limit of order k
    (velocities 1, accelerations 2, jerks 3, torque rates 1); none where the contact, a torque
    or a joint position is out (a stretch does not lower them) or s - 1 > STRETCH_MAX."""
    from toptray.planners.robot_optimal import CARTESIAN_LIMITS, STRETCH_MAX, stretch_for

    ok = {"contact": 0.99, **{k: 0.9 for k in CARTESIAN_LIMITS}, "torque": 0.6, "torque rate": 0.8,
          "joint velocity": 0.95, "position": np.full(7, -0.1)}
    assert stretch_for({**ok, "angular_acceleration": 1 + 1e-4}) == pytest.approx(np.sqrt(1 + 1e-4), rel=1e-15)
    assert stretch_for({**ok, "jerk": 1 + 3e-4, "velocity": 1 + 1e-4}) == pytest.approx(1 + 1e-4, rel=1e-15)
    assert stretch_for({**ok, "torque rate": 1 + 1e-4}) == pytest.approx(1 + 1e-4, rel=1e-15)
    assert stretch_for({**ok, "joint velocity": 1 + 2 * STRETCH_MAX}) is None
    for out in ({"contact": 1 + 1e-5}, {"torque": 1 + 1e-5}, {"position": np.r_[np.full(6, -0.1), 1e-6]}):
        assert stretch_for({**ok, "angular_acceleration": 1 + 1e-5, **out}) is None


def test_consistent_joint_guess_is_an_exact_chain_ending_at_rest():
    """The warm start's joint states are the exact cubics of its jerks (integrated here by
    JerkSegments, not by the code under test) and end at rest at the last IK position; an IK
    guess that already is such a chain is returned unchanged."""
    from toptray.piecewise import JerkSegments
    from toptray.planners.robot_optimal import consistent_joint_guess

    rng = np.random.default_rng(3)
    h = np.array([0.01, 0.0, 0.1, 0.2, 0.05, 0.0, 0.15])  # zero-length intervals occur in the mesh
    n = h.size + 1
    Q, DQ, DDQ = rng.normal(size=(n, 7)), rng.normal(size=(n, 7)), rng.normal(size=(n, 7))
    q, dq, ddq, jerk = consistent_joint_guess(h, Q, DQ, DDQ)
    nodes = np.concatenate([[True], h > 0])  # JerkSegments drops zero-length intervals
    for j in range(7):
        chain = JerkSegments.from_jerks(h, jerk[:, j], x0=Q[0, j])
        # 1e-12: round-off of sums of O(1) terms over 7 intervals
        np.testing.assert_allclose(q[nodes, j], chain.x, atol=1e-12)
        np.testing.assert_allclose(dq[nodes, j], chain.v, atol=1e-12)
        np.testing.assert_allclose(ddq[nodes, j], chain.a, atol=1e-12)
    np.testing.assert_allclose(q[-1], Q[-1], atol=1e-12)
    np.testing.assert_allclose(dq[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ddq[-1], 0.0, atol=1e-12)

    # a rest-to-rest chain: jerks with zero end velocity and acceleration (projected)
    j0 = rng.normal(size=h.size)
    rem = np.cumsum(h[::-1])[::-1] - h
    A = np.vstack([h**2 / 2 + h * rem, h])
    j0 -= np.linalg.pinv(A) @ (A @ j0)
    chain = JerkSegments.from_jerks(h, j0, x0=0.3)
    keep = np.concatenate([[0], np.cumsum(h > 0)])  # node k -> break index
    Qc, Vc, Ac = (np.repeat(getattr(chain, a)[keep][:, None], 7, axis=1) for a in ("x", "v", "a"))
    q, dq, ddq, jerk = consistent_joint_guess(h, Qc, Vc, Ac)
    # measured 7e-14 and 2e-9: the jerks are the fitted states' round-off amplified by the
    # least-squares system's conditioning (intervals from 0.01 s to 0.2 s); a wrong fit is off by O(1)
    np.testing.assert_allclose(q, Qc, atol=1e-10)
    np.testing.assert_allclose(jerk[h > 0], np.repeat(j0[h > 0][:, None], 7, axis=1), atol=1e-6)


def test_stagewise_derivatives_equal_casadis_derivatives_of_the_whole_nlp():
    """The robot NLP's Hessian and Jacobian are assembled by hand from per-stage functions
    (toptray.stagewise.stagewise_hessian, stagewise_jacobian); the reference is CasADi's own
    automatic differentiation of the whole NLP graph, on a small mesh with one interior point,
    at seeded random points (multipliers of both signs, an objective factor != 1)."""
    from toptray.robot.ocp import RobotOCP
    from toptray.robot.panda import load_panda

    rob = load_panda(Cylinder(0.008, 0.2))
    mine, ref = (RobotOCP(rob, N=2, interior=1, n_cruise=1, derivatives=d) for d in ("stagewise", "auto"))
    rng = np.random.default_rng(7)
    for _ in range(3):
        w = rng.normal(size=ref.nw)
        p = rng.uniform(0.1, 1.0, size=ref._nlp["p"].shape[0])
        lam_f, lam_g = rng.uniform(0.1, 2.0), rng.normal(size=ref.ng)
        H = [o.solver.get_function("nlp_hess_l")(w, p, lam_f, lam_g) for o in (mine, ref)]
        (g1, J1), (g0, J0) = (o.solver.get_function("nlp_jac_g")(w, p) for o in (mine, ref))
        # the same sparsity, and the same values to rounding: entries span ~15 decades at random
        # points (inverse powers of the limits), so relative to the largest entry; measured 4e-16
        for a, b in ((H[0], H[1]), (J1, J0)):
            assert a.sparsity().is_equal(b.sparsity())
            assert np.max(np.abs(a.full() - b.full())) <= 1e-13 * np.max(np.abs(b.full()))
        assert np.max(np.abs(np.array(g1) - np.array(g0))) == 0.0


@pytest.mark.slow
def test_compiled_derivatives_equal_the_stagewise_ones_and_load_from_the_cache(tmp_path, monkeypatch):
    """derivatives="compiled": the stage Hessian and Jacobian and the constraints' stage functions
    compiled with the system's C compiler give the values of CasADi's own evaluation of the same
    functions bit for bit (one operation per statement in the same order, no fused
    multiply-add: compiled.FLAGS); a second
    build loads the cached libraries without calling the compiler (CC set to a missing
    program), and so does derivatives="cached", which before the compile used CasADi's."""
    from toptray.robot.ocp import RobotOCP, compiled_function_names
    from toptray.robot.panda import load_panda

    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    rob = load_panda(Cylinder(0.008, 0.2))
    # interior=0: the smallest stage functions (node rows only), the quickest compile (~20 s)
    shape = dict(N=2, interior=0, n_cruise=1)
    ref = RobotOCP(rob, **shape, derivatives="stagewise")
    before = RobotOCP(rob, **shape, derivatives="cached")
    assert before.derivatives == "stagewise" and not list(tmp_path.glob("*.so"))
    fresh = RobotOCP(rob, **shape, derivatives="compiled")
    assert len(list(tmp_path.glob("*.so"))) == len(compiled_function_names(0))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    cached = RobotOCP(rob, **shape, derivatives="compiled")
    found = RobotOCP(rob, **shape, derivatives="cached")
    assert fresh.derivatives == cached.derivatives == found.derivatives == "compiled"
    rng = np.random.default_rng(3)
    w, p = rng.normal(size=ref.nw), rng.uniform(0.1, 1.0, size=ref._nlp["p"].shape[0])
    lam_f, lam_g = 0.9, rng.normal(size=ref.ng)
    H0 = ref.solver.get_function("nlp_hess_l")(w, p, lam_f, lam_g).full()
    g0, J0 = (v.full() for v in ref.solver.get_function("nlp_jac_g")(w, p))
    G0 = ref.solver.get_function("nlp_g")(w, p).full()
    for o in (before, fresh, cached, found):
        H = o.solver.get_function("nlp_hess_l")(w, p, lam_f, lam_g).full()
        g, J = (v.full() for v in o.solver.get_function("nlp_jac_g")(w, p))
        G = o.solver.get_function("nlp_g")(w, p).full()
        assert np.array_equal(H, H0) and np.array_equal(J, J0)
        assert np.array_equal(g, g0) and np.array_equal(G, G0) and np.array_equal(G, g0)


def test_a_library_in_the_cache_that_does_not_load_counts_as_missing(tmp_path, monkeypatch):
    """compiled.cached: None for libraries that are not in the cache, and for a file under a
    library's name that is not a loadable library (a truncated write): never an error, and
    nothing is compiled."""
    import casadi as ca

    from toptray.compiled import cached, cpu_identity, library_name

    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    x = ca.SX.sym("x")
    key = ca.Function("square", [x], [x * x]).serialize().encode()
    assert cached(["square"], [key]) is None
    (tmp_path / library_name("square", key, cpu_identity())).write_bytes(b"not a library")
    assert cached(["square"], [key]) is None


def test_a_missing_compiler_is_named(tmp_path, monkeypatch):
    import casadi as ca

    from toptray.compiled import CompileError, compiled

    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    x = ca.SX.sym("x")
    with pytest.raises(CompileError, match="no-such-compiler"):
        compiled([ca.Function("square", [x], [x * x])])


@pytest.mark.slow
def test_cli_compile_flag_reaches_the_robot_nlp(monkeypatch, capsys):
    """--compile builds the robot NLP with derivatives="compiled", and the tray-level NLP of its
    warm start too. The compiler itself is replaced by spies that return the functions unchanged
    (the compiled values are tested above and in test_compiled_tray.py), so this checks the
    wiring and that the plan still passes both checks."""
    import toptray.ocp as tray_ocp
    import toptray.robot.ocp as robot_ocp
    from toptray import compiled

    calls, tray_calls = [], []

    def spy(names, keys, build):  # (the tray-level NLP's names, else the robot's)
        (tray_calls if list(names) == list(tray_ocp.COMPILED_TRAY_FUNCTIONS) else calls).append(list(names))
        return build()

    monkeypatch.setattr(compiled, "cached_or_compiled", spy)
    robot_ocp.get_robot_ocp.cache_clear()
    tray_ocp.get_ocp.cache_clear()
    try:
        code, out, err = run(["plan", "--robot", "panda", "--compile", "--json"], capsys)
    finally:
        robot_ocp.get_robot_ocp.cache_clear()  # no NLP built with the spies outlives the test
        tray_ocp.get_ocp.cache_clear()
    assert code == 0, err
    obj = json.loads(out)
    assert obj["check_passed"] and obj["info"]["derivatives"] == "compiled"
    assert obj["info"]["tray_level_derivatives"] == "compiled"
    assert calls == [list(robot_ocp.COMPILED_FUNCTIONS)]
    assert tray_calls == [list(tray_ocp.COMPILED_TRAY_FUNCTIONS)]  # one NLP (N = 6) for all its plans


def test_cli_compile_without_a_compiler_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("TOPTRAY_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    code, out, err = run(["plan", "--robot", "panda", "--compile"], capsys)
    assert code == 2 and out == ""
    assert "needs a working C compiler" in err and "no-such-compiler" in err and err.count("\n") == 1


@pytest.mark.slow
def test_a_failed_robot_solve_is_followed_by_the_next_solver_in_order(monkeypatch):
    """The first try made to stop after one iteration (IPOPT's own cap): the first solve is
    tried again with the next solvers in order (ROBOT_ATTEMPTS without LAST_RESORT from the
    `paper` start, then from the `scurve` start, then LAST_RESORT from each), each round names
    its start and try, a failure followed by a try of the same start says which, and no further
    try is made once one converges (no tightening rounds: max_rounds=0, so the 1 kHz check is
    not the point here)."""
    import toptray.planners.robot_optimal as rp
    import toptray.robot.ocp as robot_ocp
    from toptray.planners.robot_optimal import DEFAULT_ROBOT_N, LAST_RESORT, N_CRUISE
    from toptray.robot.panda import load_panda

    patched = {k: {**v, "ipopt.max_iter": 1000} for k, v in robot_ocp.ROBOT_ATTEMPTS.items()}
    monkeypatch.setattr(robot_ocp, "ROBOT_ATTEMPTS", patched)
    task = paper_task()
    # the first try (the NLP's own solver) stops after one iteration, the others get 1000
    fresh = robot_ocp.RobotOCP(load_panda(task.body), DEFAULT_ROBOT_N, 2, N_CRUISE, options=(("ipopt.max_iter", 1),))
    monkeypatch.setattr(rp, "get_robot_ocp", lambda *args, **kwargs: fresh)
    res = plan(task, "optimal", robot="panda", max_rounds=0)
    names = list(robot_ocp.ROBOT_ATTEMPTS)
    first = [a for a in names if a not in LAST_RESORT]
    order = [(s, a) for s in ("paper", "scurve") for a in first] + [(s, a) for a in LAST_RESORT for s in ("paper", "scurve")]
    rounds = res.info["rounds"]
    assert [(r["start"], r["attempt"]) for r in rounds] == order[:len(rounds)]
    assert rounds[0]["iterations"] == 1 and rounds[0]["status"] == f"Maximum_Iterations_Exceeded ({names[0]}; re-solved, {names[1]})"
    for r, nxt in zip(rounds[:-1], order[1:]):
        assert not r["success"]
        if nxt[0] == r["start"]:
            assert r["status"].endswith(f"({r['attempt']}; re-solved, {nxt[1]})"), r["status"]
    assert rounds[-1]["success"] and rounds[-1]["status"] == "Solve_Succeeded"


@pytest.mark.slow
def test_a_tightening_round_stopped_at_the_warm_start_cap_is_finished_by_the_next_try(monkeypatch):
    """The primal-dual warm start of a tightening round stops at its own cap
    (ROBOT_WARM_MAX_ITER, here 3 instead of 150: the paper's experiment's first tightening round
    takes 11-21, depending on rounding): the round is re-solved by the first try of ROBOT_ATTEMPTS from the same
    point, which converges, and the plan passes both checks."""
    import toptray.planners.robot_optimal as rp
    import toptray.robot.ocp as robot_ocp
    from toptray.planners.robot_optimal import DEFAULT_ROBOT_N, N_CRUISE
    from toptray.robot.panda import load_panda

    monkeypatch.setattr(robot_ocp, "ROBOT_WARM_MAX_ITER", 3)
    task = paper_task()
    fresh = robot_ocp.RobotOCP(load_panda(task.body), DEFAULT_ROBOT_N, 2, N_CRUISE)
    monkeypatch.setattr(rp, "get_robot_ocp", lambda *args, **kwargs: fresh)
    res = plan(task, "optimal", robot="panda")
    rounds = res.info["rounds"]
    first_try = next(iter(robot_ocp.ROBOT_ATTEMPTS))
    assert len(rounds) >= 3 and len(rounds) % 2 == 1
    assert [r["attempt"] for r in rounds] == [first_try] + [first_try, "warm start"][::-1] * (len(rounds) // 2)
    for warm, retry in zip(rounds[1::2], rounds[2::2]):
        assert warm["iterations"] == 3 and warm["status"].startswith("Maximum_Iterations_Exceeded (warm start")
        assert retry["success"] and retry["margin"] == warm["margin"] and retry["limits"] == warm["limits"]
    assert res.status.value == "optimal" and res.check.passed, res.message


@pytest.mark.slow
def test_robot_plan_restarts_from_the_other_tray_level_start_when_no_try_converges(monkeypatch):
    """The first start's solves are made to report no convergence: the plan is made again
    from the ``scurve`` start's tray-level plan, its rounds say so, and it passes the checks."""
    import toptray.planners.robot_optimal as rp

    real, calls = rp._solve_rounds, []

    def first_start_fails(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append(out)
        if len(calls) == 1:
            for r in out["rounds"]:
                r.update(success=False, status="Maximum_Iterations_Exceeded (forced by the test)")
            out["first_converged"] = False
        return out

    monkeypatch.setattr(rp, "_solve_rounds", first_start_fails)
    res = plan(paper_task(), "optimal", robot="panda")
    assert len(calls) == 2
    starts = [r["start"] for r in res.info["rounds"]]
    assert starts[0] == "paper" and starts[-1] == "scurve" and "scurve" in starts
    assert res.status.value == "optimal" and res.check.passed, res.message


def test_robot_time_limit_spent_in_the_warm_start_exit_3_and_nothing_written(tmp_path, capsys):
    """A time limit that runs out before the robot NLP is started (in its build or the tray-level
    plans of the warm start): the plan fails saying so and where the time went (exit 3, one
    line), and no file is written."""
    out_csv = tmp_path / "robot.csv"
    code, out, err = run(["plan", "--robot", "panda", "--time-limit", "0.001", "--out", str(out_csv)], capsys)
    assert code == 3
    assert "0.001 s time limit ran out before the robot NLP was solved" in err and err.count("\n") == 1
    assert re.search(r"building the NLP took \d+\.\d\d s, the tray-level plans of its warm start \d+\.\d\d s\)", err), err
    assert not out_csv.exists()


def test_robot_time_limit_stops_the_running_solve_and_keeps_its_iterate(monkeypatch):
    """The clock is made to jump past the limit during the first robot solve (at its third
    iteration callback): IPOPT stops there (TIME_UP_STATUS, iterations 0-2 done), no other try,
    start or round begins, and the stopped iterate is returned, judged by the checks and never
    labelled optimal, with the time limit named."""
    import time

    from toptray.deadline import IterationDeadline
    from toptray.result import Status
    from toptray.deadline import TIME_UP_STATUS
    from toptray.robot.ocp import RobotOCP

    real_clock, real_eval, real_solve = time.monotonic, IterationDeadline.eval, RobotOCP.solve
    skip, calls, robot_solving = [0.0], [], [False]
    monkeypatch.setattr(time, "monotonic", lambda: real_clock() + skip[0])

    def solve_flagged(self, *args, **kwargs):  # (the tray-level solves of the warm start look too)
        robot_solving[0] = True
        try:
            return real_solve(self, *args, **kwargs)
        finally:
            robot_solving[0] = False

    def eval_with_a_jump(self, arg):
        if robot_solving[0]:
            calls.append(1)
            if len(calls) == 3:
                skip[0] = 1e6
        return real_eval(self, arg)

    monkeypatch.setattr(RobotOCP, "solve", solve_flagged)
    monkeypatch.setattr(IterationDeadline, "eval", eval_with_a_jump)
    res = plan(paper_task(), "optimal", robot="panda", time_limit=600.0)
    rounds = res.info["rounds"]
    assert len(rounds) == 1 and rounds[0]["status"] == TIME_UP_STATUS and rounds[0]["iterations"] == 2
    assert res.info["time_limit_reached"] and res.trajectory is not None
    assert res.status in (Status.FAILED, Status.FEASIBLE) and "600 s time limit ran out" in res.message


def test_a_collapsed_tray_level_interval_gives_the_robot_equal_intervals():
    """The robot mesh takes the tray-level plan's intervals (its cruise split in n_cruise) when
    the plan has all 2N + 5 of them; one its optimum collapsed (here 1e-5 s against 0.1 s) is
    dropped, and with it the layout: equal intervals instead of a ~10 us robot interval."""
    from types import SimpleNamespace

    from toptray.planners.robot_optimal import _robot_mesh

    def tray_plan(h):
        return SimpleNamespace(progress=SimpleNamespace(breaks=np.concatenate([[0.0], np.cumsum(h)])), duration=h.sum())

    N, n_cruise = 6, 4
    h = np.concatenate([[0.01], np.full(N, 0.1), [0.02, 0.5, 0.02], np.full(N, 0.1), [0.01]])
    mesh, layout = _robot_mesh(tray_plan(h), N, n_cruise)
    assert layout and mesh.size == 2 * N + 4 + n_cruise and mesh.sum() == pytest.approx(h.sum(), rel=1e-12)
    assert np.allclose(mesh[N + 2:N + 2 + n_cruise], 0.5 / n_cruise)
    h[N + 1] = 1e-5  # the ramp at the end of the acceleration phase collapsed
    mesh, layout = _robot_mesh(tray_plan(h), N, n_cruise)
    assert not layout and np.allclose(mesh, h.sum() / (2 * N + 4 + n_cruise))


def test_the_robot_nlp_residuals_are_reported_per_row_name_against_numeric_pinocchio():
    """``RobotOCP.residuals`` names each row group as the NLP lays it out: at a seeded random
    point, the rows called "torque" are the node torques of numeric ``pinocchio.rnea`` with the
    payload over the torque limits, "joint_position" and "joint_velocity" the interior points'
    q and q'/v_max of the cubic step (numpy), and each group's residual is the largest excess
    over its bounds computed here from those values. Tolerance 1e-9: the transcription matches
    numeric Pinocchio to 1e-10 (tests/test_robot_model.py); the positions are exact polynomials."""
    import casadi as ca
    import pinocchio as pin

    from toptray.model import Cylinder, Limits, Task
    from toptray.robot.ocp import NJ, get_robot_ocp
    from toptray.robot.panda import load_panda

    ocp = get_robot_ocp(0.05, 6, 2, 4, "ipopt")
    body = Cylinder(0.008, 0.2)
    robot, lim = load_panda(body, 0.05), ocp.robot.limits
    rng = np.random.default_rng(7)
    K, h = ocp.K, 0.05
    X = np.zeros((K + 1, 3 * NJ + 1))
    X[:, :NJ] = rng.uniform(lim.position_min, lim.position_max, (K + 1, NJ))
    X[:, NJ:2 * NJ] = rng.uniform(-1.2, 1.2, (K + 1, NJ)) * lim.velocity
    X[:, 2 * NJ:3 * NJ] = rng.uniform(-4.0, 4.0, (K + 1, NJ)) * lim.acceleration
    X[:, -1] = h
    U = np.zeros((K, NJ + 1))
    U[:, :NJ] = rng.uniform(-0.5, 0.5, (K, NJ)) * lim.jerk
    task = Task(np.array([0.3, 0.0, 0.1]), body, Limits())
    params = ocp.params(task, np.array([0.3, 0.0, 0.4]), 0.0, task.limits, 1.0, h)
    w = ocp.pack(X, U) / ocp.scale_vector(h)
    g = np.array(ca.Function("g", [ocp._nlp["x"], ocp._nlp["p"]], [ocp._nlp["g"]])(w, params)).ravel()
    lbg, ubg = ocp.constraint_bounds(np.zeros(3))

    data = robot.model.createData()
    names = ocp.row_names
    torque = g[names == "torque"].reshape(K, NJ)
    position = g[names == "joint_position"].reshape(K, ocp.interior, NJ)
    velocity = g[names == "joint_velocity"].reshape(K, ocp.interior, NJ)
    for k in range(K):
        q, dq, ddq, j = X[k, :NJ], X[k, NJ:2 * NJ], X[k, 2 * NJ:3 * NJ], U[k, :NJ]
        tau = pin.rnea(robot.model, data, q, dq, ddq)
        np.testing.assert_allclose(torque[k], tau / lim.torque, rtol=1e-9, atol=1e-9)
        for i in range(ocp.interior):
            t = h * (i + 1) / (ocp.interior + 1)
            np.testing.assert_allclose(position[k, i], q + dq * t + ddq * t**2 / 2 + j * t**3 / 6, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(velocity[k, i], (dq + ddq * t + j * t**2 / 2) / lim.velocity, rtol=1e-12, atol=1e-12)

    res = ocp.residuals(g, lbg, ubg)
    assert set(res) == set(names) and "dynamics_scaled" in res and "tipping" in res
    # the residuals of those groups from the values above and their bounds (|tau| <= tau_max,
    # the position range, |q'| <= v_max), with the rows' own bounds checked to be those
    assert np.all(lbg[names == "torque"] == -1.0) and np.all(ubg[names == "torque"] == 1.0)
    assert res["torque"] == pytest.approx(max(0.0, np.max(np.abs(torque)) - 1.0), abs=1e-9)
    over = np.maximum(np.maximum(lim.position_min - position, position - lim.position_max), 0.0)
    assert res["joint_position"] == pytest.approx(np.max(over), abs=1e-12)
    assert res["joint_velocity"] == pytest.approx(max(0.0, np.max(np.abs(velocity)) - 1.0), abs=1e-12)
    # accelerations up to 4 times their limits: the torques and velocities exceed theirs somewhere,
    # so a residual taken over the wrong rows would differ
    assert res["torque"] > 0.1 and res["joint_velocity"] > 0.01


def _tray_plans_with_one_off_the_line(monkeypatch, which: int, converged: bool):
    """Make the ``which``-th tray-level plan of the robot's warm start (0: the first, 1: the
    first re-plan) the plan of a line 1.4 times as long, labelled ``converged`` or not: an
    iterate that leaves the line past its end, where the Panda cannot reach (the pose 0.61 m
    along the paper's line is out of reach), as a re-plan cut short by the time limit gave."""
    import toptray.planners.robot_optimal as robot_optimal

    real, calls = robot_optimal.plan_optimal, []

    def plan_optimal(task, **kw):
        calls.append(task)
        if len(calls) - 1 != which:
            return real(task, **kw)
        traj, info = real(task.replace(delta=task.delta * 1.4), **kw)
        return traj, {**info, "converged": converged, "return_status": "User_Requested_Stop" if not converged else
                      info["return_status"]}

    monkeypatch.setattr(robot_optimal, "plan_optimal", plan_optimal)
    return calls


def test_an_unconverged_warm_start_replan_out_of_reach_keeps_the_last_guess(monkeypatch):
    """A warm-start re-plan that did not converge and leaves the arm's reach says nothing of the
    task: the plan goes on from the guess before it (the paper's line is reachable), where the
    old code reported the task infeasible (seen with --time-limit 0.4-0.55 s)."""
    calls = _tray_plans_with_one_off_the_line(monkeypatch, 1, converged=False)
    res = plan(paper_task(), "optimal", robot="panda")
    assert len(calls) == 2  # no re-plan after the one that left the line
    assert res.status.value in ("optimal", "feasible") and res.check.passed, res.message


def test_an_unconverged_first_tray_plan_out_of_reach_fails_the_robot_plan_without_calling_it_infeasible(monkeypatch):
    _tray_plans_with_one_off_the_line(monkeypatch, 0, converged=False)
    res = plan(paper_task(), "optimal", robot="panda", max_rounds=0)
    assert res.status.value == "failed" and res.trajectory is None
    assert "did not converge (User_Requested_Stop)" in res.message and "leaves the Panda's reach" in res.message


def test_a_converged_tray_plan_out_of_reach_is_still_infeasible(monkeypatch):
    """The other side of the two tests above: a converged tray-level plan lies on the line, so
    an arm that cannot reach it there cannot carry out the task."""
    _tray_plans_with_one_off_the_line(monkeypatch, 0, converged=True)
    res = plan(paper_task(), "optimal", robot="panda", max_rounds=0)
    assert res.status.value == "infeasible" and "inverse kinematics" in res.message


#: largest tilt [deg] of a level-tray robot plan on its 1 kHz samples: the NLP holds the tray
#: normal's horizontal components within LEVEL_BAND (1e-5, 0.0006 deg) at 3 points per interval,
#: and between them the joint cubics keep it within a few times that (0.0009 deg measured on the
#: paper's experiment); 0.01 deg, ten times that, still moves the paper cylinder's centre of
#: pressure by only 0.2 % of its radius (h/2 tan(theta) / r)
LEVEL_TILT_DEG = 0.01
#: how much faster than the S-curve a level robot plan may be: the NLP lets the tray lean by
#: LEVEL_BAND (1e-5 rad) at its interior points, and a lean theta raises the tipping-limited
#: acceleration g r / h_com by g theta, a fraction theta h_com / r of it (1.25e-4 for the paper's
#: cylinder), which shortens an acceleration-limited plan by about half that; 2e-4 covers it with
#: room, and the 1e-6 of contact excess the planner accepts
LEVEL_FASTER_TOL = 2e-4


def test_a_level_tray_robot_plan_keeps_the_tray_level_and_is_never_faster_than_the_s_curve(tmp_path, capsys):
    """``--robot panda --no-tilt``: the arm keeps the tray level (``RobotOCP(level=True)``), the
    robot's baseline without tray rotation. Judged on the exported CSV: the independent check
    with the joint columns passes; the tray normal from the CSV's quaternions stays within
    LEVEL_TILT_DEG of vertical; and the plan is never faster than the exact S-curve of the same
    line (the time optimum of a level tray under the same limits and contact conditions, exact
    against ruckig in test_scurve; the robot only adds constraints), within LEVEL_FASTER_TOL."""
    out_csv = tmp_path / "level.csv"
    code, out, err = run(["plan", "--robot", "panda", "--no-tilt", "--json", "--out", str(out_csv)], capsys)
    assert code == 0, err
    obj = json.loads(out)
    assert obj["status"] == "optimal" and obj["check_passed"] and obj["info"]["tilt"] is False
    cols = read_csv(out_csv)
    qx, qy = np.asarray(cols["qx"]), np.asarray(cols["qy"])
    normal_z = 1 - 2 * (qx**2 + qy**2)  # R[2, 2] of the (unit) quaternion: the normal's z component
    assert np.degrees(np.arccos(np.clip(normal_z, -1.0, 1.0))).max() <= LEVEL_TILT_DEG
    scurve = plan(paper_task(), "scurve")
    assert obj["duration"] >= scurve.duration * (1 - LEVEL_FASTER_TOL)
    code, out, err = run(["check", str(out_csv), "--robot", "panda", "--json"], capsys)
    assert code == 0 and json.loads(out)["passed"], err


def test_the_level_tray_nlp_holds_the_normal_vertical_at_every_point():
    """The level rows of RobotOCP(level=True), after all the others in every stage: equalities at
    the nodes, free at the fixed first node, LEVEL_BAND at the nodes 1 and K - 1 (next to the
    rest states, like the line) and at the interior points; a tilting NLP has none. Their other
    forms (LEVEL_ROWS): the relaxed band at every node but the first and at the interior points;
    the line and level rows of every node as bands.""" 
    from toptray.robot.ocp import INNER_LINE_BAND, LEVEL_BAND, LEVEL_RELAXED_BAND, NXS, free_line_nodes, get_robot_ocp

    tilting, level = (get_robot_ocp(0.05, 6, 2, 4, "ipopt", "stagewise", lv) for lv in (False, True))
    assert level.n_path == tilting.n_path + 2 * (1 + level.interior) and tilting.n_level == 0
    lbg, ubg = level.constraint_bounds(np.zeros(3))
    rows = NXS + level.n_path
    for k in range(level.K):
        first = k * rows + rows - level.n_level
        assert set(level.row_names[first:first + level.n_level]) == {"level"}
        node, inner = slice(first, first + 2), slice(first + 2, first + level.n_level)
        expect = np.inf if k == 0 else LEVEL_BAND if k in free_line_nodes(level.K) else 0.0
        assert np.all(lbg[node] == -expect) and np.all(ubg[node] == expect), k
        assert np.all(lbg[inner] == -LEVEL_BAND) and np.all(ubg[inner] == LEVEL_BAND), k
    # the other rows keep their bounds
    keep = np.ones(lbg.size, bool)
    for k in range(level.K):
        keep[k * rows + rows - level.n_level:(k + 1) * rows] = False
    lbt, ubt = tilting.constraint_bounds(np.zeros(3))
    assert np.array_equal(lbg[keep], lbt) and np.array_equal(ubg[keep], ubt)
    # the relaxed form: LEVEL_RELAXED_BAND at every level row but the first node's
    lbr, ubr = level.constraint_bounds(np.zeros(3), level_rows="relaxed")
    assert np.array_equal(lbr[keep], lbt) and np.array_equal(ubr[keep], ubt)
    for k in range(level.K):
        first = k * rows + rows - level.n_level
        node, inner = slice(first, first + 2), slice(first + 2, first + level.n_level)
        expect = np.inf if k == 0 else LEVEL_RELAXED_BAND
        assert np.all(lbr[node] == -expect) and np.all(ubr[node] == expect), k
        assert np.all(lbr[inner] == -LEVEL_RELAXED_BAND) and np.all(ubr[inner] == LEVEL_RELAXED_BAND), k
    # the node bands: every node's line and level rows within INNER_LINE_BAND and LEVEL_BAND
    # instead of equalities (the first node's stay free); every other bound the same
    lbc, ubc = level.constraint_bounds(np.zeros(3), level_rows="node bands")
    changed = np.zeros(lbg.size, bool)
    for k in range(1, level.K):
        line, lv = slice(k * rows + NXS, k * rows + NXS + 2), slice(k * rows + rows - level.n_level, k * rows + rows - level.n_level + 2)
        free = k in free_line_nodes(level.K)
        assert np.all(lbc[line] == (-np.inf if free else -INNER_LINE_BAND)) and np.all(ubc[line] == -lbc[line])
        assert np.all(lbc[lv] == -LEVEL_BAND) and np.all(ubc[lv] == LEVEL_BAND)
        changed[line] = changed[lv] = True
    assert np.array_equal(lbc[~changed], lbg[~changed]) and np.array_equal(ubc[~changed], ubg[~changed])
    # a tilting NLP has no level rows: "node bands" bands its node line rows alone (TILTING_TRIES),
    # and the relaxed form is refused
    lbt, ubt = tilting.constraint_bounds(np.zeros(3))
    lbn, ubn = tilting.constraint_bounds(np.zeros(3), level_rows="node bands")
    rows_t = NXS + tilting.n_path
    changed = np.zeros(lbt.size, bool)
    for k in range(1, tilting.K):
        line = slice(k * rows_t + NXS, k * rows_t + NXS + 2)
        free = k in free_line_nodes(tilting.K)
        assert np.all(lbn[line] == (-np.inf if free else -INNER_LINE_BAND)) and np.all(ubn[line] == -lbn[line])
        changed[line] = True
    assert np.array_equal(lbn[~changed], lbt[~changed]) and np.array_equal(ubn[~changed], ubt[~changed])
    with pytest.raises(ValueError):
        tilting.constraint_bounds(np.zeros(3), level_rows="relaxed")


def test_a_level_plan_whose_first_try_fails_tries_the_other_forms_of_its_rows_and_keeps_the_one_that_converged(
        tmp_path, capsys, monkeypatch):
    """A level NLP whose tries fail (here made to, and the node-band try after them; on a 2 cm
    line with a 3 mm x 5 cm cylinder they run to the iteration cap) is tried next with the other
    forms of its rows (LEVEL_TRIES, with the first try's solver): the node bands, then the
    relaxed band; the tightening rounds keep the form that converged, and the plan says so. Judged on the exported CSV: the independent check passes and the tray stays within
    LEVEL_TILT_DEG of vertical (the relaxed band allows sqrt(2) 1e-4 rad = 0.008 deg at the
    constraint points)."""
    from toptray.planners.robot_optimal import LEVEL_TRIES
    from toptray.robot.ocp import LEVEL_RELAXED_BAND, LEVEL_ROWS, RobotOCP

    assert LEVEL_TRIES == ("node bands", "relaxed")
    real_solve, calls = RobotOCP.solve, []

    def three_tries_fail(self, *args, **kwargs):
        sol = real_solve(self, *args, **kwargs)
        calls.append(kwargs["level_rows"])
        if len(calls) <= 3:
            sol = {**sol, "success": False, "status": "Maximum_Iterations_Exceeded"}
        return sol

    monkeypatch.setattr(RobotOCP, "solve", three_tries_fail)
    out_csv = tmp_path / "relaxed.csv"
    code, out, err = run(["plan", "--robot", "panda", "--no-tilt", "--json", "--out", str(out_csv)], capsys)
    assert code == 0, err
    obj = json.loads(out)
    rounds = obj["info"]["rounds"]
    assert calls[:4] == [LEVEL_ROWS[0], LEVEL_ROWS[0], "node bands", "relaxed"]
    assert [r["attempt"] for r in rounds[:4]] == ["kkt-error", "filter", "node bands", "relaxed"]
    assert [r["level_rows"] for r in rounds[:4]] == calls[:4]
    assert rounds[3]["success"] and len(rounds) >= 5  # (a tightening round)
    assert all(r["level_rows"] == "relaxed" for r in rounds[3:]) and set(calls[3:]) == {"relaxed"}
    assert obj["status"] == "optimal" and obj["check_passed"]
    assert obj["info"]["level_rows"] == "relaxed" and obj["info"]["level_band"] == LEVEL_RELAXED_BAND
    cols = read_csv(out_csv)
    qx, qy = np.asarray(cols["qx"]), np.asarray(cols["qy"])
    normal_z = 1 - 2 * (qx**2 + qy**2)
    assert np.degrees(np.arccos(np.clip(normal_z, -1.0, 1.0))).max() <= LEVEL_TILT_DEG
    code, out, err = run(["check", str(out_csv), "--robot", "panda", "--json"], capsys)
    assert code == 0 and json.loads(out)["passed"], err


def test_a_level_tightening_round_whose_warm_start_fails_tries_the_node_bands_next(monkeypatch):
    """A level plan's tightening round whose primal-dual warm start fails with the node
    equalities (here made to, and the next try too: stopped by their time limit at once; on a
    3 cm line, 4 mm x 0.1 m, the first ran to its iteration cap, and the primal tries after it
    too) is warm-started again with the node bands (LEVEL_WARM_TRY), then solved with them from
    the same point without multipliers, before any primal try with the equalities; the later
    rounds keep that form and the plan is verified optimal, level, and never faster than the
    S-curve beyond LEVEL_FASTER_TOL. The paper's experiment: its level plan has two tightening
    rounds."""
    from toptray.planners.robot_optimal import LEVEL_WARM_TRY
    from toptray.robot.ocp import LEVEL_BAND, LEVEL_ROWS, RobotOCP

    real_solve, calls = RobotOCP.solve, []

    def two_warm_starts_cut_short(self, *args, **kwargs):
        warm = args[5] is not None
        calls.append((warm, kwargs["level_rows"]))
        if warm and len(calls) <= 3:
            kwargs["time_left"] = 0.0  # (IPOPT stops at its first deadline check: not converged)
        return real_solve(self, *args, **kwargs)

    monkeypatch.setattr(RobotOCP, "solve", two_warm_starts_cut_short)
    task = paper_task()
    res = plan(task, "optimal", robot="panda", tilt=False, compile=False)
    rounds = res.info["rounds"]
    assert calls[:4] == [(False, LEVEL_ROWS[0]), (True, LEVEL_ROWS[0]), (True, "node bands"), (False, "node bands")]
    assert [r["attempt"] for r in rounds[:4]] == ["kkt-error", "warm start", LEVEL_WARM_TRY, "node bands"]
    assert [r["success"] for r in rounds[:4]] == [True, False, False, True]
    assert all(c == (True, "node bands") for c in calls[4:])  # (later rounds, if any: that form)
    assert res.status.value == "optimal" and res.check.passed
    assert res.info["level_rows"] == "node bands" and res.info["level_band"] == LEVEL_BAND
    assert res.check.metrics["max_tilt_deg"] <= LEVEL_TILT_DEG
    assert res.duration >= plan(task, "scurve").duration * (1 - LEVEL_FASTER_TOL)


def test_a_short_level_line_whose_intervals_collapse_converges_with_the_node_bands(monkeypatch):
    """The level NLP on a 2 cm line with a 3 mm x 5 cm cylinder (found by the release property
    profile): its optimum has no cruise, the node equalities at the ends of the collapsed
    intervals nearly repeat each other, and the tries of the first pass (kkt-error, filter) run
    to the 600-iteration cap (measured: 22-34 s each; before the node bands every try did, and
    the plan failed after 163 s). Shorter than LEVEL_BANDS_FIRST_BELOW, the line is first solved
    with the node bands, which converge (111 + 15 iterations measured, 1.4 s compiled). With that
    threshold at 0 the pass's tries come first: here they are cut short (stopped by their time
    limit at once, so the test is quick), and the node-band try after them must give a verified
    optimal plan, the same, never faster than the S-curve beyond LEVEL_FASTER_TOL."""
    import toptray.planners.robot_optimal as robot_mod
    from toptray.robot.ocp import LEVEL_ROWS, RobotOCP

    task = Task(np.array([0.02, 0.0, 0.0]), Cylinder(0.003, 0.05, 0.0038170350741115974, 1.0))
    assert task.distance < robot_mod.LEVEL_BANDS_FIRST_BELOW
    first = plan(task, "optimal", robot="panda", tilt=False, compile=False)
    assert first.info["rounds"][0]["attempt"] == "node bands" and first.info["rounds"][0]["success"]
    assert first.status.value == "optimal" and first.check.passed and first.info["level_rows"] == "node bands"
    assert first.duration >= plan(task, "scurve").duration * (1 - LEVEL_FASTER_TOL)

    monkeypatch.setattr(robot_mod, "LEVEL_BANDS_FIRST_BELOW", 0.0)
    real_solve = RobotOCP.solve

    def first_try_cut_short(self, *args, **kwargs):
        if kwargs["level_rows"] == LEVEL_ROWS[0] and args[5] is None:
            kwargs["time_left"] = 0.0  # (IPOPT stops at its first deadline check: not converged)
        return real_solve(self, *args, **kwargs)

    monkeypatch.setattr(RobotOCP, "solve", first_try_cut_short)
    res = plan(task, "optimal", robot="panda", tilt=False, compile=False)
    rounds = res.info["rounds"]
    assert [r["attempt"] for r in rounds[:3]] == ["kkt-error", "filter", "node bands"]
    assert not rounds[1]["success"] and rounds[2]["success"]
    assert res.status.value == "optimal" and res.check.passed and res.info["level_rows"] == "node bands"
    assert res.duration >= plan(task, "scurve").duration * (1 - LEVEL_FASTER_TOL)
    # (the node bands from the same guess, first or after the cut-short tries: the same optimum,
    # to the NLP's tolerance)
    assert res.duration == pytest.approx(first.duration, rel=1e-6)
    # the CLI's summary names the form (the default one it leaves unsaid), and, CasADi having
    # evaluated the NLP (compile=False), says what --compile would do; not for a compiled plan
    at_start = task.replace(start=np.array(res.info["start"]))
    summary = cli._summary(at_start, res, [], 1)
    assert "in the form 'node bands'" in summary
    assert res.info["derivatives"] == "stagewise" and f"  hint      {cli.COMPILE_HINT}" in summary.splitlines()
    res.info["derivatives"] = "compiled"
    assert "hint" not in cli._summary(at_start, res, [], 1)


def test_the_plot_of_a_robot_plan_measures_progress_from_the_robot_s_start(tmp_path, capsys, monkeypatch):
    """A robot plan's line starts where --start-q puts the tray, not at --start's origin: the
    figure's progress along the line runs from 0 to the line's length (before, it was offset by
    the start point, 0.29 m on this line)."""
    import toptray.plot

    figures = []
    real = toptray.plot.figure
    monkeypatch.setattr(toptray.plot, "figure", lambda result, task: figures.append(real(result, task)) or figures[-1])
    code, out, err = run(["plan", "--robot", "panda", "--delta", "0.2", "0", "0", "--plot", str(tmp_path / "r.png")], capsys)
    assert code == 0, err
    progress = figures[0].axes[0].lines[0].get_ydata()
    # (the check holds a robot plan's start and end within robot_optimal.LINE_TOL = 1e-4 m; the start
    # point reported is the forward kinematics of q0 itself, so the first sample is there to rounding)
    assert abs(progress[0]) < 1e-9 and progress[-1] == pytest.approx(0.2, abs=1e-4)


def test_a_node_its_neighbour_s_seed_misses_is_reached_from_the_reachability_path():
    """Found by the release profile's level robot plans: this task (0.53 m at -137 deg azimuth)
    was reported infeasible, the warm start's IK failing at 89 % of the line, although its
    reachability check had passed: seeded node after node, that IK ran on another branch and
    missed a pose near the workspace boundary that the reachability path reaches. Seeded from
    that path too (toptray.planners.robot_optimal._reach_seed), the pose is reached and the plan
    verified (the tilting plan; the level one then fails to converge, a typed failure)."""
    from toptray.model import Limits

    task = Task(np.array([-0.385594, -0.361945, 0.0]), Cylinder(0.01139, 0.05236, friction=0.91),
                Limits(0.6, 8.18, 1.18e4, 2.61, 9.0, 1.71e4), margin=0.3)
    res = plan(task, "optimal", robot="panda")
    assert res.ok and res.check.passed, res.message


def _tilting_solves_cut_short(monkeypatch, until_level: bool):
    """Make every solve of the tilting robot NLP stop at once (its time limit 0: IPOPT stops at
    its first deadline check, not converged); with ``until_level`` only those made before the
    level robot NLP was solved (LEVEL_START). Returns the calls as (level NLP, cut short)."""
    from toptray.robot.ocp import RobotOCP

    real_solve, calls = RobotOCP.solve, []

    def solve(self, *args, **kwargs):
        level_seen = any(level for level, _ in calls)
        cut = not self.level and not (until_level and level_seen)
        calls.append((self.level, cut))
        if cut:
            kwargs["time_left"] = 0.0
        return real_solve(self, *args, **kwargs)

    monkeypatch.setattr(RobotOCP, "solve", solve)
    return calls


def test_a_tilting_plan_whose_starts_all_fail_is_solved_from_the_level_robot_optimum(monkeypatch):
    """Where no try of the tilting robot NLP's first solve converges from the `paper` and the
    `scurve` starts (here made to; found on a 9 cm line back, left and up, where all six tries
    ran to their iteration caps), the level robot NLP is solved and the tilting NLP again from
    its optimum, a feasible point of it (LEVEL_START): the plan is a verified optimum, tilting,
    and its rounds name that start; the monotone tries of LAST_RESORT are not needed."""
    from toptray.planners.robot_optimal import LAST_RESORT, LEVEL_START

    calls = _tilting_solves_cut_short(monkeypatch, until_level=True)
    res = plan(Task(np.array([0.2, 0.0, 0.0]), Cylinder(0.008, 0.2)), "optimal", robot="panda", compile=False)
    rounds = res.info["rounds"]
    first = [r for r in rounds if r["start"] != LEVEL_START]
    assert {r["start"] for r in first} == {"paper", "scurve"} and not any(r["success"] for r in first)
    assert not any(r["attempt"] in LAST_RESORT for r in rounds)
    level = [r for r in rounds if r.get("nlp") == "level"]
    assert level and all(r["start"] == LEVEL_START for r in level) and level[-1]["success"]
    assert rounds[-1]["start"] == LEVEL_START and rounds[-1].get("nlp") is None and rounds[-1]["success"]
    assert any(lv for lv, _ in calls) and not calls[-1][1]
    assert res.status.value == "optimal" and res.check.passed and not res.info["level_fallback"]
    assert res.info["level_rows"] is None and res.check.metrics["max_tilt_deg"] > 1.0  # (it tilts)


def test_a_tilting_plan_no_solve_of_which_converges_returns_the_level_robot_optimum(monkeypatch):
    """Where no solve of the tilting robot NLP converges at all (here made to: from both
    analytic starts, from the level robot optimum and with LAST_RESORT's tries), the plan is
    the level robot NLP's optimum: verified (the Cartesian and joint checks), the tray level,
    never faster than the S-curve beyond LEVEL_FASTER_TOL, and reported `feasible`, not
    optimal, saying why."""
    from toptray.planners.robot_optimal import LAST_RESORT, LEVEL_START

    calls = _tilting_solves_cut_short(monkeypatch, until_level=False)
    task = Task(np.array([0.2, 0.0, 0.0]), Cylinder(0.008, 0.2))
    res = plan(task, "optimal", robot="panda", compile=False)
    rounds = res.info["rounds"]
    assert any(r["attempt"] in LAST_RESORT for r in rounds)
    assert not any(r["success"] for r in rounds if r.get("nlp") != "level")
    assert any(r["start"] == LEVEL_START and r.get("nlp") is None for r in rounds)
    assert all(cut for level, cut in calls if not level)
    assert res.status.value == "feasible" and res.check.passed and res.info["level_fallback"]
    assert not res.info["optimal"] and res.info["converged"]
    assert "keeps the tray level" in res.message and "NOT optimal" in res.message
    assert res.info["level_rows"] is not None and res.check.metrics["max_tilt_deg"] <= LEVEL_TILT_DEG
    assert res.duration >= plan(task, "scurve").duration * (1 - LEVEL_FASTER_TOL)
    # the CLI's summary says the tray was kept level, and why; its tray-level reference is the
    # tilting one of the warm start (not called level)
    summary = cli._summary(task.replace(start=np.array(res.info["start"])), res, [], 1)
    assert "the tray kept level (no tilting solve converged)" in summary and "level tray-level optimum" not in summary


def test_a_tilting_first_solve_whose_tries_fail_tries_the_node_line_bands_next(monkeypatch):
    """Where the tries of a tilting robot NLP's first solve fail with the node line equalities
    (here made to: stopped by their time limit at once; found on a 7 cm line, where the
    intervals collapsed and the line multipliers reached 1e18), the next try from the same start
    has every node's line rows within the interior points' band (TILTING_TRIES, "node bands"):
    the plan is a verified optimum from the `paper` start, its tightening rounds keep that form
    (``info["line_rows"]``), and no other start is needed."""
    from toptray.planners.robot_optimal import TILTING_TRIES
    from toptray.robot.ocp import LEVEL_ROWS, RobotOCP

    real_solve, forms = RobotOCP.solve, []

    def equalities_cut_short(self, *args, **kwargs):
        forms.append(kwargs["level_rows"])
        if kwargs["level_rows"] == LEVEL_ROWS[0] and args[5] is None:
            kwargs["time_left"] = 0.0  # (IPOPT stops at its first deadline check: not converged)
        return real_solve(self, *args, **kwargs)

    monkeypatch.setattr(RobotOCP, "solve", equalities_cut_short)
    res = plan(Task(np.array([0.2, 0.0, 0.0]), Cylinder(0.008, 0.2)), "optimal", robot="panda", compile=False)
    rounds = res.info["rounds"]
    assert [r["attempt"] for r in rounds[:3]] == ["kkt-error", "filter", TILTING_TRIES[0]]
    assert [r["success"] for r in rounds[:3]] == [False, False, True] and {r["start"] for r in rounds} == {"paper"}
    assert set(forms[2:]) == {"node bands"}  # (the tightening rounds, if any, keep the form)
    assert res.status.value == "optimal" and res.check.passed
    assert res.info["line_rows"] == "node bands" and res.info["level_rows"] is None and not res.info["level_fallback"]
