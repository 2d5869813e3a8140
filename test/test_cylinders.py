"""Cylinder constraints (cylinders.py, eqs. 13-15 and 20-22 corrected): lengths against the corrected
printed equations, dc/dq and rates/accelerations against finite differences, the closed-form inverse
against the forward map, stroke errors, and the design rules of the chosen mounts (config comments)."""
from __future__ import annotations

import numpy as np
import pytest

from excavator_ros.model import cylinders as C
from excavator_ros.model import kinematics as K
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import MAX_STROKE_RATIO, load_config
from excavator_ros.model.trajectories import paper_path

FD_STEP = 1e-6
STROKE_MARGIN = 0.05         # the design rules stated in config/excavator.yaml
MIN_MOMENT_ARM_M = 0.4


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


def random_q(arm, n, seed=0):
    return np.random.default_rng(seed).uniform(arm.joint_lower, arm.joint_upper, (n, 3))


def in_stroke(arm, c):
    low, high = C.stroke_limits(arm)
    return np.all((c >= low) & (c <= high), axis=-1)


def smooth_motion(arm, t):
    """q(t) around the configuration at mid-stroke, analytic qd, qdd."""
    mid = C.joints_from_lengths(arm, 0.5 * np.add(*C.stroke_limits(arm)))
    half = 0.15 * (arm.joint_upper - arm.joint_lower)
    w = np.array([0.9, 1.3, 0.6])
    arg = w * t[:, None] + np.array([0.1, 0.5, 1.5])
    return mid + half * np.sin(arg), half * w * np.cos(arg), -half * w ** 2 * np.sin(arg)


def rel_err(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def test_lengths_equal_the_corrected_eqs_13_to_15(arm):
    cfg = arm.cfg
    q = random_q(arm, 30)
    l1, l2 = arm.lengths[:2]
    ax, az = arm.boom_foot
    s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
    s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
    s23, c23 = np.sin(q[:, 1] + q[:, 2]), np.cos(q[:, 1] + q[:, 2])
    h0 = cfg.cylinders.boom_cylinder.from_.xz_m        # on base_link
    h1 = cfg.cylinders.boom_cylinder.to.xz_m           # on the boom
    h12 = cfg.cylinders.stick_cylinder.from_.xz_m      # on the boom
    h21 = cfg.cylinders.stick_cylinder.to.xz_m         # on the stick
    h13 = cfg.cylinders.bucket_cylinder.from_.xz_m     # on the boom
    h31 = cfg.cylinders.bucket_cylinder.to.xz_m        # on the bucket
    eq13 = np.hypot(h1[0] * c1 - h1[1] * s1 + ax - h0[0], h1[0] * s1 + h1[1] * c1 + az - h0[1])
    eq14 = np.hypot(l1 + h21[0] * c2 - h21[1] * s2 - h12[0], h21[0] * s2 + h21[1] * c2 - h12[1])
    eq15 = np.hypot(l1 + l2 * c2 + h31[0] * c23 - h31[1] * s23 - h13[0],
                    l2 * s2 + h31[0] * s23 + h31[1] * c23 - h13[1])
    np.testing.assert_allclose(C.lengths(arm, q), np.stack([eq13, eq14, eq15], -1), atol=1e-12)


def test_jacobian_equals_the_corrected_eqs_20_to_22(arm):
    cfg = arm.cfg
    q = random_q(arm, 30, seed=8)
    l1, l2 = arm.lengths[:2]
    ax, az = arm.boom_foot
    s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
    s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
    s23, c23 = np.sin(q[:, 1] + q[:, 2]), np.cos(q[:, 1] + q[:, 2])
    h0, h1 = cfg.cylinders.boom_cylinder.from_.xz_m, cfg.cylinders.boom_cylinder.to.xz_m
    h12, h21 = cfg.cylinders.stick_cylinder.from_.xz_m, cfg.cylinders.stick_cylinder.to.xz_m
    h13, h31 = cfg.cylinders.bucket_cylinder.from_.xz_m, cfg.cylinders.bucket_cylinder.to.xz_m
    c = C.lengths(arm, q)
    eq20 = ((h0[0] - ax) * (h1[0] * s1 + h1[1] * c1) - (h0[1] - az) * (h1[0] * c1 - h1[1] * s1)) / c[:, 0]
    eq21 = ((l1 - h12[0]) * (-h21[0] * s2 - h21[1] * c2) - h12[1] * (h21[0] * c2 - h21[1] * s2)) / c[:, 1]
    eq22 = ((l1 - h13[0]) * (-l2 * s2 - h31[0] * s23 - h31[1] * c23)
            - h13[1] * (l2 * c2 + h31[0] * c23 - h31[1] * s23)) / c[:, 2]
    dc3_dtheta3 = ((l1 + l2 * c2 - h13[0]) * (-h31[0] * s23 - h31[1] * c23)
                   + (l2 * s2 - h13[1]) * (h31[0] * c23 - h31[1] * s23)) / c[:, 2]
    jac = C.jacobian(arm, q)
    np.testing.assert_allclose(jac[:, 0, 0], eq20, atol=1e-12)
    np.testing.assert_allclose(jac[:, 1, 1], eq21, atol=1e-12)
    np.testing.assert_allclose(jac[:, 2, 1], eq22, atol=1e-12)
    np.testing.assert_allclose(jac[:, 2, 2], dc3_dtheta3, atol=1e-12)


def test_mount_points_span_the_lengths(arm):
    q = random_q(arm, 10, seed=1)
    points = C.mount_points(arm, q)
    assert list(points) == list(arm.cylinder_names)
    span = np.stack([np.linalg.norm(p_to - p_from, axis=-1) for p_from, p_to in points.values()], -1)
    np.testing.assert_allclose(span, C.lengths(arm, q), atol=1e-12)


def test_jacobian_matches_central_differences(arm):
    for q in random_q(arm, 20, seed=2):
        fd = np.stack([(C.lengths(arm, q + dq) - C.lengths(arm, q - dq)) / (2 * FD_STEP)
                       for dq in FD_STEP * np.eye(3)], axis=-1)
        assert rel_err(C.jacobian(arm, q), fd) < 1e-7


def test_jacobian_structure_follows_the_mounts(arm):
    jac = C.jacobian(arm, random_q(arm, 50, seed=3))
    # boom cylinder: theta1 only; stick cylinder (boom -> stick): theta2 only; bucket (boom -> bucket): theta2, theta3
    zero = 1e-12 * np.max(np.abs(jac))     # d . perp(d) = 0 up to rounding
    assert np.all(np.abs(jac[:, 0, 1:]) < zero) and np.all(np.abs(jac[:, 1, [0, 2]]) < zero)
    assert np.all(np.abs(jac[:, 2, 0]) < zero) and np.all(np.abs(np.diagonal(jac, axis1=1, axis2=2)) > 0)


def test_rates_and_accelerations_match_differences_along_a_motion(arm):
    dt = 1e-4
    t = np.linspace(0.0, 6.0, 31)
    q, qd, qdd = smooth_motion(arm, t)
    c = C.lengths(arm, q)
    c_p, c_m = C.lengths(arm, smooth_motion(arm, t + dt)[0]), C.lengths(arm, smooth_motion(arm, t - dt)[0])
    assert rel_err(C.rates(arm, q, qd), (c_p - c_m) / (2 * dt)) < 1e-7
    assert rel_err(C.accelerations(arm, q, qd, qdd), (c_p - 2 * c + c_m) / dt ** 2) < 1e-5


def test_acceleration_splits_into_jacobian_and_bias(arm):
    t = np.linspace(0.0, 3.0, 7)
    q, qd, qdd = smooth_motion(arm, t)
    jac = C.jacobian(arm, q)
    np.testing.assert_allclose(C.rates(arm, q, qd), np.einsum("nij,nj->ni", jac, qd), atol=1e-12)
    np.testing.assert_allclose(C.accelerations(arm, q, qd, qdd),
                               np.einsum("nij,nj->ni", jac, qdd) + C.bias(arm, q, qd), atol=1e-10)
    assert np.max(np.abs(C.bias(arm, q, qd))) > 0          # the second-order term is really there


def test_angles_to_lengths_to_angles(arm):
    q = random_q(arm, 5000, seed=4)
    c = C.lengths(arm, q)
    keep = in_stroke(arm, c)
    assert keep.sum() > 1000
    np.testing.assert_allclose(C.joints_from_lengths(arm, c[keep]), q[keep], atol=1e-9)


def test_every_length_inside_the_strokes_assembles_inside_the_joint_limits(arm):
    """lengths -> angles -> lengths over the whole stroke box, corners included: the joint limits enclose
    everything the strokes allow (the cylinders are the end stops)."""
    low, high = C.stroke_limits(arm)
    rng = np.random.default_rng(5)
    corners = low + (high - low) * np.array(np.meshgrid(*[[0.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T
    c = np.concatenate([low + (high - low) * rng.random((3000, 3)), corners])
    q = C.joints_from_lengths(arm, c)
    assert np.all((q >= arm.joint_lower) & (q <= arm.joint_upper))
    np.testing.assert_allclose(C.lengths(arm, q), c, atol=1e-9)


def test_motion_from_lengths_recovers_joint_motion(arm):
    t = np.linspace(0.0, 6.0, 40)
    q, qd, qdd = smooth_motion(arm, t)
    c, cd, cdd = C.lengths(arm, q), C.rates(arm, q, qd), C.accelerations(arm, q, qd, qdd)
    assert np.all(in_stroke(arm, c))
    q2, qd2, qdd2 = C.joints_from_lengths(arm, c, cd, cdd)
    np.testing.assert_allclose(q2, q, atol=1e-9)
    np.testing.assert_allclose(qd2, qd, atol=1e-9)
    np.testing.assert_allclose(qdd2, qdd, atol=1e-8)
    assert C.joints_from_lengths(arm, c, cd)[2] is None


def test_single_sample(arm):
    q = 0.5 * (arm.joint_lower + arm.joint_upper)
    c = C.lengths(arm, q)
    assert c.shape == (3,) and C.jacobian(arm, q).shape == (3, 3)
    np.testing.assert_allclose(C.joints_from_lengths(arm, c), q, atol=1e-9)


@pytest.mark.parametrize("cylinder, end", [(0, "low"), (1, "high"), (2, "low"), (2, "high")])
def test_stroke_violation_names_cylinder_sample_and_range(arm, cylinder, end):
    low, high = C.stroke_limits(arm)
    c = np.tile(0.5 * (low + high), (6, 1))
    c[4, cylinder] = low[cylinder] - 0.01 if end == "low" else high[cylinder] + 0.01
    with pytest.raises(K.ReachError) as err:
        C.joints_from_lengths(arm, c)
    name = arm.cylinder_names[cylinder]
    assert (err.value.index, err.value.reason, err.value.name) == (4, "stroke", name)
    assert f"{low[cylinder]:.6g}" in str(err.value) and f"{high[cylinder]:.6g}" in str(err.value)
    assert str(err.value).startswith("point 4 (")


def test_stroke_check_passes_inside(arm):
    low, high = C.stroke_limits(arm)
    assert C.stroke_check(arm, np.stack([low, high, 0.5 * (low + high)])) is None


# ---------------------------------------------------------------------------------- design rules
@pytest.fixture(scope="module")
def digging_q(arm):
    paths = [paper_path(arm.cfg, name, rate_hz=20.0) for name in arm.cfg.digging.profiles]
    return np.concatenate([K.inverse(arm, p.xz, p.phi) for p in paths])


def test_digging_stays_inside_the_strokes_with_margin(arm, digging_q):
    fraction = C.stroke_fraction(arm, C.lengths(arm, digging_q))
    assert fraction.min() >= STROKE_MARGIN and fraction.max() <= 1.0 - STROKE_MARGIN


def test_digging_moment_arms_are_large(arm, digging_q):
    arms = np.abs(np.diagonal(C.jacobian(arm, digging_q), axis1=-2, axis2=-1))
    assert arms.min() >= MIN_MOMENT_ARM_M


def test_stroke_ratio(arm):
    low, high = C.stroke_limits(arm)
    assert np.all(high / low <= MAX_STROKE_RATIO)


def test_no_dead_centre_inside_limits_and_strokes(arm):
    axes = [np.linspace(lo, hi, 40) for lo, hi in zip(arm.joint_lower, arm.joint_upper)]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    keep = in_stroke(arm, C.lengths(arm, q))
    arms = np.diagonal(C.jacobian(arm, q[keep]), axis1=-2, axis2=-1)
    assert np.all(np.sign(arms) == C.senses(arm))
