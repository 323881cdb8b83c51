"""The Panda model, the CasADi kinematics/dynamics against numeric Pinocchio, IK and the joint check."""

import numpy as np
import pinocchio as pin
import pytest

from toptray.errors import Infeasible
from toptray.model import Cylinder, paper_task
from toptray.robot.casadi_dynamics import CasadiRobot, UnsupportedJoint, robot_functions
from toptray.robot.check import check_joint_samples
from toptray.robot.ik import solve_ik, tray_pose
from toptray.robot.panda import PANDA_LIMITS, TRAY_FRAME, load_panda, ready_configuration
from toptray.planners.robot_optimal import reachability, start_configuration

# both sides compute the same products of 7 rotations in double precision; 1e-10 leaves four
# orders of magnitude above the ~1e-14 rounding seen for torques of O(10 N m)
TOL = 1e-10


@pytest.fixture(scope="module")
def robot():
    return load_panda(Cylinder(0.008, 0.2))


def test_model_has_the_arm_the_tray_frame_and_the_payload(robot):
    m = robot.model
    assert m.nq == 7 and m.nv == 7
    assert np.array_equal(m.upperPositionLimit, PANDA_LIMITS.position_max)
    assert np.array_equal(m.effortLimit, PANDA_LIMITS.torque)
    bare = load_panda(Cylinder(0.008, 0.2, mass=1e-12), tray_mass=1e-12)
    added = m.inertias[7].mass - bare.model.inertias[7].mass
    # object + default tray plate; rel 1e-9 covers the 1e-12 kg stand-ins of the bare model
    assert added == pytest.approx(robot.body.mass + 0.3, rel=1e-9)
    # the tray frame sits tray_offset above the flange along the flange axis
    data = m.createData()
    q = pin.randomConfiguration(m)
    pin.framesForwardKinematics(m, data, q)
    flange = data.oMf[m.getFrameId("panda_link8")]
    tray = data.oMf[m.getFrameId(TRAY_FRAME)]
    assert np.allclose(tray.translation, flange.translation + robot.tray_offset * flange.rotation[:, 2], atol=1e-12)


def test_casadi_transcription_matches_numeric_pinocchio_on_100_random_states(robot):
    m, fid = robot.model, robot.tray_frame
    fn = robot_functions(m, fid, backend="transcription")
    data = m.createData()
    rng = np.random.default_rng(7)
    ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    worst = 0.0
    for _ in range(100):
        q = pin.randomConfiguration(m)
        v, a = rng.normal(scale=2.0, size=7), rng.normal(scale=10.0, size=7)
        tau = pin.rnea(m, data, q, v, a)
        pin.forwardKinematics(m, data, q, v, a)
        pin.updateFramePlacements(m, data)
        M = data.oMf[fid]
        V = pin.getFrameVelocity(m, data, fid, ref)
        A = pin.getFrameClassicalAcceleration(m, data, fid, ref)
        p, R, vel, om, acc, al = (np.array(x) for x in fn["frame"](q, v, a))
        for ours, theirs in ((np.array(fn["rnea"](q, v, a)).ravel(), tau), (p.ravel(), M.translation), (R, M.rotation),
                             (vel.ravel(), V.linear), (om.ravel(), V.angular), (acc.ravel(), A.linear), (al.ravel(), A.angular)):
            worst = max(worst, float(np.max(np.abs(ours - theirs))))
        # joint placements of the forward pass (forwardKinematics' oMi)
        world = CasadiRobot(m)._placements(q)[1]
        for i in range(1, m.njoints):
            assert np.allclose(np.array(world[i][0]), data.oMi[i].rotation, atol=TOL)
            assert np.allclose(np.array(world[i][1]).ravel(), data.oMi[i].translation, atol=TOL)
    assert worst < TOL


@pytest.mark.parametrize("body", [Cylinder(0.008, 0.2), Cylinder(0.03, 0.12, mass=1.7), Cylinder(0.004, 0.3, mass=0.05)])
def test_object_torques_from_parameters_match_numeric_pinocchio_with_the_object_in_the_model(body):
    """The robot NLP's torques: the robot without the object, the object's mass, centre of mass
    and inertia as CasADi symbols, added inside the RNEA of joint 7 (``rnea_load``, the
    transcription) and as Newton-Euler torques J^T w (``rigid_body_torques``, what the
    pinocchio.casadi backend uses); both against numeric pinocchio.rnea of the model with the
    object's inertia added to joint 7, on 100 seeded random states per object; three objects
    of very different mass and shape."""
    import casadi as ca

    from toptray.robot.casadi_dynamics import rigid_body_torques

    full = load_panda(body)
    arm = full.without_object()
    assert arm.model.inertias[7].mass == pytest.approx(full.model.inertias[7].mass - body.mass, rel=1e-12)
    fn = robot_functions(arm.model, arm.tray_frame, backend="transcription")
    q, dq, ddq = (ca.SX.sym(n, 7) for n in ("q", "dq", "ddq"))
    m, r, h = ca.SX.sym("m"), ca.SX.sym("r"), ca.SX.sym("h")
    sym = Cylinder.symbolic(r, h, 0.5)
    com, inertia = ca.vertcat(0, 0, sym.com_height), m * ca.diag(ca.vertcat(*sym.gyration_sq))
    _, R, vel, om, acc, al = fn["frame"](q, dq, ddq)
    newton_euler = fn["rnea"](q, dq, ddq) + rigid_body_torques(
        R, vel, om, acc, al, dq, m, com, inertia, ca.DM(np.asarray(arm.model.gravity.linear)))
    f = ca.Function("tau", [q, dq, ddq, m, r, h], [fn["rnea_load"](q, dq, ddq, m, com, inertia), newton_euler])
    data = full.model.createData()
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(100):
        qv = pin.randomConfiguration(full.model)
        v, a = rng.normal(scale=2.0, size=7), rng.normal(scale=10.0, size=7)
        ref = pin.rnea(full.model, data, qv, v, a)
        for ours in f(qv, v, a, body.mass, body.radius, body.height):
            worst = max(worst, float(np.max(np.abs(np.array(ours).ravel() - ref))))
    assert worst < TOL


def test_robot_nlp_is_shared_by_every_object():
    """The object is a parameter of the robot NLP: plans of different objects with the same
    tray offset use one NLP (and, with --compile, one compiled library)."""
    from toptray.robot.ocp import PARAMS, get_robot_ocp

    assert {"mass", "radius", "height", "friction"} <= set(PARAMS)
    a = get_robot_ocp(0.05, 2, 0, 1, "ipopt")
    assert get_robot_ocp(0.05, 2, 0, 1, "ipopt") is a and a.robot.body is None


def test_pinocchio_casadi_backend_agrees_when_available(robot):
    pytest.importorskip("pinocchio.casadi")
    a = robot_functions(robot.model, robot.tray_frame, backend="pinocchio")
    b = robot_functions(robot.model, robot.tray_frame, backend="transcription")
    q, v, acc = pin.randomConfiguration(robot.model), np.ones(7), np.ones(7)
    assert np.allclose(np.array(a["rnea"](q, v, acc)), np.array(b["rnea"](q, v, acc)), atol=TOL)
    load = (0.3, np.array([0.01, -0.02, 0.1]), np.diag([2e-3, 3e-3, 1e-3]))
    assert np.allclose(np.array(a["rnea_load"](q, v, acc, *load)), np.array(b["rnea_load"](q, v, acc, *load)), atol=TOL)


def test_unsupported_joint_types_fail_clearly():
    m = pin.Model()
    m.addJoint(0, pin.JointModelTranslation(), pin.SE3.Identity(), "slider3d")
    with pytest.raises(UnsupportedJoint, match="slider3d.*JointModelTranslation"):
        CasadiRobot(m)
    m = pin.Model()
    m.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(UnsupportedJoint, match="nq != nv"):
        CasadiRobot(m)


def test_ready_configuration_holds_the_tray_level_within_the_limits(robot):
    q = ready_configuration(robot)
    _, R = tray_pose(robot, q)
    assert R[2, 2] > 1 - 1e-12
    assert np.all(q > PANDA_LIMITS.position_min) and np.all(q < PANDA_LIMITS.position_max)
    assert np.array_equal(start_configuration(robot, None), q)


def test_ik_reaches_a_pose_and_reports_an_unreachable_one(robot):
    q0 = ready_configuration(robot)
    p0, _ = tray_pose(robot, q0)
    q, err = solve_ik(robot, p0 + [0.05, 0.02, -0.03], (0, 0, 1), q0)
    p, R = tray_pose(robot, q)
    # the IK stops below an error of 1e-11 (position and normal): 1e-9 m and 1e-12 hold with room
    assert np.allclose(p, p0 + [0.05, 0.02, -0.03], atol=1e-9) and R[2, 2] > 1 - 1e-12
    with pytest.raises(Infeasible, match="not reachable"):
        solve_ik(robot, [2.0, 0.0, 0.5], (0, 0, 1), q0)


def test_reachability_names_where_the_line_leaves_the_workspace(robot):
    q0 = ready_configuration(robot)
    p0, _ = tray_pose(robot, q0)
    task = paper_task().replace(delta=np.array([1.5, 0.0, 0.0]), start=p0)
    with pytest.raises(Infeasible, match=r"leaves the workspace at \d\.\d+ m of 1\.500 m"):
        reachability(robot, task, q0)


def test_start_configuration_must_be_valid_and_level(robot):
    from toptray.errors import InvalidInput

    with pytest.raises(InvalidInput, match="7 finite"):
        start_configuration(robot, [0.0] * 6)
    with pytest.raises(InvalidInput, match="q4 = 0.0000 rad is outside"):
        start_configuration(robot, [0.0] * 7)
    q = ready_configuration(robot).copy()
    q[5] += 0.2
    with pytest.raises(InvalidInput, match="not level"):
        start_configuration(robot, q)


def test_a_tilted_start_configuration_is_refused_with_a_level_one_that_passes(robot):
    """The refusal names a nearby level configuration, printed as --start-q arguments: taken as
    they are printed, they pass the level check (the tray normal within 1e-4 deg of z, pinocchio's
    forward kinematics) with the tray at the same point (1e-6 m: IK tolerance and the printed
    digits) and near the given joints (the IK's null-space pull towards them)."""
    from toptray.errors import InvalidInput

    q = ready_configuration(robot).copy()
    q[5] += 0.05  # tilts the tray by about 3 deg
    with pytest.raises(InvalidInput, match="not level") as info:
        start_configuration(robot, q)
    message = str(info.value)
    assert "\n" not in message
    suggested = np.array([float(v) for v in message.split("--start-q ")[1].split()])
    assert suggested.shape == (7,)
    q_level = start_configuration(robot, suggested)
    p_given, _ = tray_pose(robot, q)
    p_level, R_level = tray_pose(robot, q_level)
    assert np.degrees(np.arccos(min(R_level[2, 2], 1.0))) < 1e-4
    assert np.linalg.norm(p_level - p_given) < 1e-6
    assert np.max(np.abs(q_level - q)) < 0.1


def test_joint_check_finds_a_velocity_and_a_torque_violation(robot):
    q0 = ready_configuration(robot)
    t = np.arange(0.0, 0.5, 1e-3)
    # joint 1 at 1.2 x its velocity limit (constant velocity: exact for finite differences)
    q = np.tile(q0, (t.size, 1))
    q[:, 0] += 1.2 * PANDA_LIMITS.velocity[0] * t
    rep = check_joint_samples(robot, t, q)
    assert not rep.passed and any("joint 1 velocity" in v for v in rep.violations)
    # a difference of exact linear samples over 1 ms steps: round-off only
    assert rep.metrics["max_joint_velocity_ratio"][0] == pytest.approx(1.2, rel=1e-9)
    # at rest the torques are the gravity torques (numeric pinocchio), far below the limits here
    rest = check_joint_samples(robot, t, np.tile(q0, (t.size, 1)))
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0)
    assert rest.passed
    # rnea(q, 0, 0) and computeGeneralizedGravity sum in different orders: ~1e-11 relative
    assert rest.metrics["max_joint_torque_ratio_all"] == pytest.approx(np.max(np.abs(g) / PANDA_LIMITS.torque), rel=1e-9)
