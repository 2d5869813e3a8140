"""Kinematics (kinematics.py, eqs. 7-12, 16-19 corrected): inverse against forward, analytic derivatives
against finite differences, the transforms against the paper's matrix product, reach errors."""
from __future__ import annotations

import numpy as np
import pytest

from excavator_ros.model import kinematics as K
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import BODY_NAMES, load_config

FD_STEP = 1e-6


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


def random_q(arm, n, seed=0):
    return np.random.default_rng(seed).uniform(arm.joint_lower, arm.joint_upper, (n, 3))


def smooth_motion(arm, t):
    """q(t) inside the joint limits with analytic qd, qdd (a different frequency per joint)."""
    mid, half = 0.5 * (arm.joint_lower + arm.joint_upper), 0.4 * (arm.joint_upper - arm.joint_lower)
    w = np.array([0.7, 1.1, 1.7])
    phase = np.array([0.3, 1.0, 2.0])
    arg = w * t[:, None] + phase
    return mid + half * np.sin(arg), half * w * np.cos(arg), -half * w ** 2 * np.sin(arg)


def rel_err(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def central_jacobian(f, q):
    cols = []
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = FD_STEP
        cols.append((f(q + dq) - f(q - dq)) / (2 * FD_STEP))
    return np.stack(cols, axis=-1)


def test_inverse_of_forward_recovers_q_and_tip(arm):
    q = random_q(arm, 2000)
    tip, phi = K.tip_position(arm, q), q.sum(axis=-1)
    q_back = K.inverse(arm, tip, phi)
    assert np.max(np.abs(q_back - q)) < 1e-9
    assert np.max(np.abs(K.tip_position(arm, q_back) - tip)) < 1e-9


def test_single_sample_shapes(arm):
    q = random_q(arm, 1)[0]
    assert K.tip_position(arm, q).shape == (2,)
    assert K.tip_jacobian(arm, q).shape == (3, 3)
    assert K.transforms(arm, q).shape == (3, 4, 4)
    q_back = K.inverse(arm, K.tip_position(arm, q), q.sum())
    assert q_back.shape == (3,)
    np.testing.assert_allclose(q_back, q, atol=1e-9)


def test_transforms_equal_the_paper_matrix_product(arm):
    """eqs. (7)-(9) multiplied out, with the paper's (x, y) mapped to base_link (x, z) and the offset A."""
    q = random_q(arm, 20, seed=1)
    l1, l2, _ = arm.lengths
    to_base = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])  # paper y -> our z
    offset = np.eye(4)
    offset[[0, 1], 3] = arm.boom_foot

    def paper(theta, length):
        c, s = np.cos(theta), np.sin(theta)
        return np.array([[c, -s, 0, length], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    for qi, frames in zip(q, K.transforms(arm, q)):
        chain = offset @ paper(qi[0], 0.0)
        products = [chain, chain @ paper(qi[1], l1), chain @ paper(qi[1], l1) @ paper(qi[2], l2)]
        for ours, theirs in zip(frames, products):
            np.testing.assert_allclose(ours, to_base @ theirs @ to_base.T, atol=1e-12)


def test_tip_is_eq12_with_the_corrected_translation(arm):
    q = random_q(arm, 20, seed=2)
    l1, l2, l3 = arm.lengths
    t1, t12, t123 = q[:, 0], q[:, 0] + q[:, 1], q.sum(axis=1)
    x = arm.boom_foot[0] + l1 * np.cos(t1) + l2 * np.cos(t12) + l3 * np.cos(t123)
    z = arm.boom_foot[1] + l1 * np.sin(t1) + l2 * np.sin(t12) + l3 * np.sin(t123)
    np.testing.assert_allclose(K.tip_position(arm, q), np.stack([x, z], -1), atol=1e-12)


def test_tip_jacobian_matches_central_differences(arm):
    def pose(q):
        return np.concatenate([K.tip_position(arm, q), [q.sum()]])

    for q in random_q(arm, 20, seed=4):
        assert rel_err(K.tip_jacobian(arm, q), central_jacobian(pose, q)) < 1e-7


@pytest.mark.parametrize("body", BODY_NAMES)
def test_point_jacobian_matches_central_differences(arm, body):
    local = np.array([0.7, -0.4])
    for q in random_q(arm, 10, seed=5):
        fd = central_jacobian(lambda qq: K.point_position(arm, qq, body, local), q)
        analytic = K.point_jacobian(arm, q, body, local)
        if body == "base":
            assert np.all(analytic == 0) and np.all(fd == 0)
        else:
            assert rel_err(analytic, fd) < 1e-7


@pytest.mark.parametrize("body", BODY_NAMES[1:])
def test_velocity_and_acceleration_match_differences_along_a_motion(arm, body):
    local = np.array([1.3, 0.6])
    dt = 1e-4
    t = np.linspace(0.0, 5.0, 26)
    q, qd, qdd = smooth_motion(arm, t)
    qp, _, _ = smooth_motion(arm, t + dt)
    qm, _, _ = smooth_motion(arm, t - dt)
    pos = K.point_position(arm, q, body, local)
    pos_p, pos_m = K.point_position(arm, qp, body, local), K.point_position(arm, qm, body, local)
    vel_fd = (pos_p - pos_m) / (2 * dt)
    acc_fd = (pos_p - 2 * pos + pos_m) / dt ** 2
    assert rel_err(K.point_velocity(arm, q, qd, body, local), vel_fd) < 1e-7
    assert rel_err(K.point_acceleration(arm, q, qd, qdd, body, local), acc_fd) < 1e-5


def test_tip_velocity_and_acceleration_are_eqs_16_17(arm):
    t = np.linspace(0.0, 4.0, 9)
    q, qd, qdd = smooth_motion(arm, t)
    jac = K.tip_jacobian(arm, q)
    np.testing.assert_allclose(K.tip_velocity(arm, q, qd), np.einsum("nij,nj->ni", jac[:, :2], qd), atol=1e-12)
    # eq. (17) literally: second derivative of the eq. (12) matrix applied to (l3, 0), plus the a1, a2 column
    l1, l2, l3 = arm.lengths
    phi = np.cumsum(q, axis=1)
    phid, phidd = np.cumsum(qd, axis=1), np.cumsum(qdd, axis=1)
    acc = sum(length * np.stack([-np.sin(phi[:, k]) * phidd[:, k] - np.cos(phi[:, k]) * phid[:, k] ** 2,
                                 np.cos(phi[:, k]) * phidd[:, k] - np.sin(phi[:, k]) * phid[:, k] ** 2], -1)
              for k, length in enumerate((l1, l2, l3)))
    np.testing.assert_allclose(K.tip_acceleration(arm, q, qd, qdd), acc, atol=1e-10)


def test_inverse_motion_recovers_the_joint_motion(arm):
    t = np.linspace(0.0, 6.0, 50)
    q, qd, qdd = smooth_motion(arm, t)
    tip = K.tip_position(arm, q)
    vel, acc = K.tip_velocity(arm, q, qd), K.tip_acceleration(arm, q, qd, qdd)
    q2, qd2, qdd2 = K.inverse_motion(arm, tip, vel, acc, q.sum(1), qd.sum(1), qdd.sum(1))
    np.testing.assert_allclose(q2, q, atol=1e-9)
    np.testing.assert_allclose(qd2, qd, atol=1e-9)
    np.testing.assert_allclose(qdd2, qdd, atol=1e-8)


def _reachable_targets(arm, n=5):
    q = random_q(arm, n, seed=7)
    return K.tip_position(arm, q), q.sum(axis=1)


def test_too_far_names_the_sample(arm):
    tip, phi = _reachable_targets(arm)
    tip[3] = arm.boom_foot + 2.0 * arm.lengths.sum() * np.array([1.0, 0.0])
    with pytest.raises(K.ReachError) as err:
        K.inverse(arm, tip, phi)
    assert (err.value.index, err.value.reason) == (3, "too far")
    assert str(err.value).startswith("point 3 (x=") and "out of reach" in str(err.value)


def test_too_close_names_the_sample(arm):
    tip, phi = _reachable_targets(arm)
    # put the wrist exactly on the boom foot: r = 0 < |l1 - l2|
    tip[2] = arm.boom_foot + arm.lengths[2] * K.unit(phi[2])
    with pytest.raises(K.ReachError) as err:
        K.inverse(arm, tip, phi)
    assert (err.value.index, err.value.reason) == (2, "too close")


def test_joint_limit_names_the_sample_and_joint(arm):
    tip, phi = _reachable_targets(arm)
    q_bad = 0.5 * (arm.joint_lower + arm.joint_upper)
    q_bad[2] = arm.joint_upper[2] + 0.2          # only the bucket out of range
    tip[4], phi[4] = K.tip_position(arm, q_bad), q_bad.sum()
    with pytest.raises(K.ReachError) as err:
        K.inverse(arm, tip, phi)
    assert (err.value.index, err.value.reason, err.value.name) == (4, "joint limit", "bucket_joint")
    assert "bucket_joint" in str(err.value)


def test_first_failure_wins(arm):
    tip, phi = _reachable_targets(arm)
    tip[1] = arm.boom_foot + 3.0 * arm.lengths.sum() * np.array([0.0, 1.0])
    tip[4] = arm.boom_foot + arm.lengths[2] * K.unit(phi[4])
    with pytest.raises(K.ReachError) as err:
        K.inverse(arm, tip, phi)
    assert err.value.index == 1


def test_wrap_to_limits_keeps_equivalent_angles(arm):
    q = random_q(arm, 100, seed=9)
    shifted = q + 2 * np.pi * np.random.default_rng(1).integers(-3, 4, q.shape)
    np.testing.assert_allclose(K.wrap_to_limits(arm, shifted), q, atol=1e-12)
