"""The jerk-limited S-curve against ruckig (an independent time-optimal generator)."""

import math

import numpy as np
import pytest

from conftest import ruckig_duration
from toptray.scurve import rest_to_rest, symmetric_rest_to_rest_batch

ruckig = pytest.importorskip("ruckig")


def random_case(rng):
    """Log-uniform over wide ranges, so that every profile shape occurs (with and without
    cruise, triangular and trapezoidal acceleration on either side)."""
    return (
        10 ** rng.uniform(-4, 0.5),  # distance
        10 ** rng.uniform(-1.5, 0.7),  # v_max
        10 ** rng.uniform(-1, 1.5),  # a_acc
        10 ** rng.uniform(-1, 1.5),  # a_dec
        10 ** rng.uniform(0.5, 4),  # j_max
    )


def test_duration_equals_ruckig_on_random_cases():
    rng = np.random.default_rng(20241212)
    worst = 0.0
    for _ in range(250):
        case = random_case(rng)
        ours = rest_to_rest(*case).duration
        ref = ruckig_duration(*case)
        rel = abs(ours - ref) / ref
        worst = max(worst, rel)
        assert rel <= 1e-6, f"case {case}: {ours} vs ruckig {ref}"


def test_profile_reaches_the_target_at_rest_within_limits():
    rng = np.random.default_rng(7)
    for _ in range(60):
        p, v, aa, ad, j = random_case(rng)
        prof = rest_to_rest(p, v, aa, ad, j)
        sig = prof.signal()
        # exact end state (rounding only)
        assert sig.x[-1] == pytest.approx(p, rel=1e-12, abs=1e-15)
        assert abs(sig.v[-1]) <= 1e-12 * max(1.0, v)
        assert abs(sig.a[-1]) <= 1e-12 * max(aa, ad)
        t = np.linspace(0, prof.duration, 4001)
        vel, acc, jerk = (sig.evaluate(t, k) for k in (1, 2, 3))
        assert vel.max() <= v * (1 + 1e-12) and vel.min() >= -1e-12 * v
        assert acc.max() <= aa * (1 + 1e-12) and acc.min() >= -ad * (1 + 1e-12)
        assert np.abs(jerk).max() <= j * (1 + 1e-12)


def test_triangular_closed_form():
    """Short move, limits never reached: v = (p sqrt(j)/2)^(2/3), T = 4 (p / (2 j))^(1/3)."""
    p, j = 1e-3, 100.0
    prof = rest_to_rest(p, 10.0, 100.0, 100.0, j)
    assert prof.duration == pytest.approx(4 * (p / (2 * j)) ** (1 / 3), rel=1e-13)  # closed form: round-off


def test_batch_matches_scalar():
    p = np.geomspace(1e-4, 3.0, 40)
    a = np.geomspace(0.5, 20.0, 40)
    d, jk = symmetric_rest_to_rest_batch(p, 2.6, a, 6000.0)
    for i in range(40):
        prof = rest_to_rest(p[i], 2.6, a[i], a[i], 6000.0)
        # the same closed forms evaluated vectorised: round-off, amplified by the cube roots and
        # square roots of short moves; a different branch of the case analysis is off by O(1)
        np.testing.assert_allclose(d[i], prof.durations, rtol=1e-10, atol=1e-15)
        np.testing.assert_array_equal(jk[i], prof.jerks)


def test_rejects_bad_limits():
    with pytest.raises(ValueError):
        rest_to_rest(1.0, 0.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        rest_to_rest(math.nan, 1.0, 1.0, 1.0, 1.0)
