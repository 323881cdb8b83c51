"""The 3D contact model: backends agree, it reduces to Eq. 2, and closed forms hold."""

import math

import casadi as ca
import numpy as np
import pytest

from toptray import Cylinder, Task
from toptray.check import contact_quantities
from toptray.model import GRAVITY
from toptray.physics import contact_state, eq2_as_printed
from toptray.trajectory import Samples

G = GRAVITY
PAPER_BODY = Cylinder(0.008, 0.2)


def rot_y(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_states(n, seed):
    rng = np.random.default_rng(seed)
    R = np.array([random_rotation(rng) for _ in range(n)])
    return R, rng.normal(size=(n, 3)) * 2, rng.normal(size=(n, 3)) * 5, rng.normal(size=(n, 3)) * 3


def test_numpy_and_casadi_evaluate_the_same_function():
    """The optimizer evaluates contact_state on CasADi symbols; it must be the numpy function."""
    R_s = ca.SX.sym("R", 3, 3)
    w_s, al_s, a_s = ca.SX.sym("w", 3), ca.SX.sym("al", 3), ca.SX.sym("a", 3)
    st = contact_state(PAPER_BODY, R_s, w_s, al_s, a_s, margin=0.1, min_normal_fraction=0.05)
    outs = list(st.force) + list(st.moment) + [st.lift, st.tipping, st.sliding, st.torsion]
    f = ca.Function("contact", [R_s, w_s, al_s, a_s], [ca.vertcat(*outs)])
    R, w, al, a = random_states(50, seed=1)
    st_np = contact_state(PAPER_BODY, R, w, al, a, margin=0.1, min_normal_fraction=0.05)
    outs_np = np.column_stack(list(st_np.force) + list(st_np.moment) + [st_np.lift, st_np.tipping, st_np.sliding, st_np.torsion])
    for i in range(50):
        sym = np.array(f(R[i], w[i], al[i], a[i])).ravel()
        # same arithmetic in a different order: agreement to rounding
        np.testing.assert_allclose(sym, outs_np[i], rtol=1e-12, atol=1e-12)


def test_matches_the_independent_world_frame_newton_euler():
    """physics.contact_state (tray frame, per unit mass) against check.contact_quantities
    (world frame, full inertia tensors): two separate implementations of the same balance."""
    body = Cylinder(0.02, 0.15, mass=0.3, friction=0.7)
    R, w, al, a = random_states(200, seed=2)
    z = np.zeros((200, 3))
    smp = Samples(np.arange(200.0), z, z, a, z, np.zeros((200, 4)), R, w, al, z)
    task = Task(np.array([1.0, 0, 0]), body)
    ref = contact_quantities(smp, task)
    st = contact_state(body, R, w, al, a)
    m = body.mass
    fn = m * st.normal
    np.testing.assert_allclose(fn, ref["normal_force"], rtol=1e-12, atol=1e-12)
    cop_tray = np.column_stack(st.cop())
    cop_world = np.einsum("nij,nj->ni", R[:, :, :2], cop_tray)
    # the CoP is a moment divided by the normal force, which these random states bring down to
    # 5 mN (|CoP| up to 50 m): measured 6e-14 relative; 1e-9 leaves room for other BLAS builds,
    # a wrong lever arm or sign is off by O(1) relative
    np.testing.assert_allclose(cop_world, ref["cop"], rtol=1e-9, atol=1e-12)
    ft = m * np.hypot(st.force[0], st.force[1])
    np.testing.assert_allclose(ft, np.linalg.norm(ref["tangential_force"], axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m * st.moment[2], ref["torsion"], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_planar_case_reduces_to_eq2_with_alpha_against_the_lean(seed):
    """With alpha = -phi'' the acceleration of Eq. 2 puts the 3D CoP exactly on the rear edge."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        theta = rng.uniform(-1.2, 1.2)
        phi = rng.uniform(-0.4, 0.6)
        phid = rng.uniform(-2.5, 2.5)
        phidd = rng.uniform(-9, 9)
        a = eq2_as_printed(PAPER_BODY, theta, phi, phid, -phidd)
        den = 0.1 * math.cos(theta + phi) - 0.008 * math.sin(theta + phi)
        if den <= 1e-3 or not math.isfinite(a):
            continue
        # lean about world y tilts the normal towards +x, the line's horizontal direction
        st = contact_state(
            PAPER_BODY,
            rot_y(phi),
            [0.0, phid, 0.0],
            [0.0, phidd, 0.0],
            [a * math.cos(theta), 0.0, a * math.sin(theta)],
        )
        if st.normal <= 0:
            continue
        sx, sy = st.cop()
        assert sy == pytest.approx(0.0, abs=1e-12)
        # exactly on the rear edge: s = -r along the tray's forward axis (Eq. 2 solved for a and
        # fed back: round-off of that division only)
        assert sx == pytest.approx(-PAPER_BODY.radius, rel=1e-9)


def test_eq2_read_with_the_lean_acceleration_overstates_the_limit():
    """The paper's Table-1 reading (alpha = +phi'') lets the object tip backwards."""
    theta, phi, phidd = math.pi / 8, 0.05, 6.0
    a_printed = eq2_as_printed(PAPER_BODY, theta, phi, 0.0, +phidd)
    a_correct = eq2_as_printed(PAPER_BODY, theta, phi, 0.0, -phidd)
    kR = PAPER_BODY.inertia_base / PAPER_BODY.mass
    den = 0.1 * math.cos(theta + phi) - 0.008 * math.sin(theta + phi)
    assert a_printed - a_correct == pytest.approx(2 * kR * phidd / den, rel=1e-12)
    st = contact_state(PAPER_BODY, rot_y(phi), [0, 0, 0], [0, phidd, 0], [a_printed * math.cos(theta), 0, a_printed * math.sin(theta)])
    assert st.tipping < 0  # beyond the rear edge


def test_pure_rotation_tips_backwards_above_g_r_m_over_I_R():
    """Hand calculation, written independently of the model.

    Level tray, R fixed, the tray starts to lean forward (about +y, normal towards +x) with
    angular acceleration phi''. The centre of mass, c = h/2 above R, accelerates forward by
    c phi''; the tray must supply F = m (c phi'', 0, g) and the moment about R
    M_y = I_O phi'' + c F_x = (I_O + m c^2) phi'' = I_R phi''. The normal force F_z = m g sits at
    s with s x F_z z = M_y y -> s_x = -M_y / (m g) = -I_R phi'' / (m g): behind R. The object
    tips backwards when |s_x| > r, i.e. phi'' > g r m / I_R."""
    body = PAPER_BODY
    r, h, m = body.radius, body.height, body.mass
    I_R = m * (3 * r * r + h * h) / 12 + m * (h / 2) ** 2
    limit = G * r * m / I_R
    assert limit == pytest.approx(5.879, abs=2e-3)  # the physics note's 5.9 rad/s^2
    for phidd, tips in ((0.9 * limit, False), (1.1 * limit, True)):
        s_x_hand = -I_R * phidd / (m * G)
        st = contact_state(body, np.eye(3), [0, 0, 0], [0, phidd, 0], [0, 0, 0])
        sx, _ = st.cop()
        assert sx == pytest.approx(s_x_hand, rel=1e-12)
        assert sx < 0  # the rear edge (motion would be towards +x)
        assert (st.tipping < 0) == tips


def test_level_tray_tipping_limit_closed_form():
    """Horizontal acceleration a on a level tray: the CoP reaches the edge at a = g r / (h/2)."""
    body = Cylinder(0.01, 0.3)
    a_tip = G * body.radius / (body.height / 2)
    for factor, safe in ((0.999, True), (1.001, False)):
        st = contact_state(body, np.eye(3), [0, 0, 0], [0, 0, 0], [factor * a_tip, 0, 0])
        assert (st.tipping >= 0) == safe
        assert st.cop_ratio(body.radius) == pytest.approx(factor, rel=1e-12)


def test_level_tray_sliding_limit_closed_form():
    """A short, wide object slides at a = mu g."""
    body = Cylinder(0.05, 0.02, friction=0.3)
    for factor, safe in ((0.999, True), (1.001, False)):
        st = contact_state(body, np.eye(3), [0, 0, 0], [0, 0, 0], [0, factor * 0.3 * G, 0])
        assert (st.sliding >= 0) == safe
        assert st.tipping > 0  # it does not tip first
        assert st.friction_ratio(body.friction) == pytest.approx(factor, rel=1e-12)


def test_lift_off_under_free_fall():
    st = contact_state(PAPER_BODY, np.eye(3), [0, 0, 0], [0, 0, 0], [0, 0, -1.01 * G])
    assert st.lift < 0
    st = contact_state(PAPER_BODY, np.eye(3), [0, 0, 0], [0, 0, 0], [0, 0, -0.99 * G])
    assert st.lift > 0


def test_margin_shrinks_radius_and_friction():
    body = Cylinder(0.01, 0.3)
    a = 0.95 * G * body.radius / (body.height / 2)
    st0 = contact_state(body, np.eye(3), [0, 0, 0], [0, 0, 0], [a, 0, 0], margin=0.0)
    st1 = contact_state(body, np.eye(3), [0, 0, 0], [0, 0, 0], [a, 0, 0], margin=0.1)
    assert st0.tipping > 0 > st1.tipping
