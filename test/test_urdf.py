"""URDF generation and the Arm's read-back from Pinocchio (urdf.py, arm.py).

Cross-checks: Table 1 read back out of the Pinocchio model equals the configuration; the corrected
eqs. (11)/(12) forward kinematics equal Pinocchio's own frame placements (an independent implementation).
"""
from __future__ import annotations

import pickle
import re

import numpy as np
import pinocchio
import pytest

from excavator_ros.model import kinematics
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import JOINT_NAMES, LINK_NAMES, default_urdf_path, load_config
from excavator_ros.model.urdf import build_model, urdf_from_config, write_urdf


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def arm(cfg):
    return Arm.from_config(cfg)


def random_q(arm, n, seed=0):
    return np.random.default_rng(seed).uniform(arm.joint_lower, arm.joint_upper, (n, 3))


def test_checked_in_urdf_is_generated_from_the_config(cfg):
    assert default_urdf_path().read_text(encoding="utf-8") == urdf_from_config(cfg), \
        "urdf/excavator.urdf is stale: regenerate it with `excavator urdf` (urdf.write_urdf)"


def test_generation_is_deterministic(cfg, tmp_path):
    path = write_urdf(cfg, tmp_path / "sub" / "a.urdf")
    assert path.read_text() == urdf_from_config(load_config())


def test_table1_read_back_from_pinocchio(cfg, arm):
    for k, name in enumerate(LINK_NAMES):
        link = getattr(cfg.links, name)
        inertia = arm.model.inertias[arm.joint_ids[k]]
        assert inertia.mass == pytest.approx(link.mass_kg, rel=1e-12)
        # about the centre of mass, around the joint axis (y): Table 1's "inertia moment"
        assert inertia.inertia[1, 1] == pytest.approx(link.inertia_yy_kg_m2, rel=1e-12)
        np.testing.assert_allclose(inertia.lever[[0, 2]], link.com_xz_m, rtol=0, atol=1e-12)
        assert arm.lengths[k] == pytest.approx(link.length_m, rel=1e-12)
    np.testing.assert_allclose(arm.boom_foot, cfg.base.boom_foot_xz_m, atol=1e-12)
    for k, joint in enumerate(JOINT_NAMES):
        limits = getattr(cfg.joints, joint)
        assert (arm.joint_lower[k], arm.joint_upper[k]) == (limits.lower_rad, limits.upper_rad)
    np.testing.assert_allclose(arm.model.gravity.linear, [0.0, 0.0, -cfg.gravity_m_s2])


def test_inertia_tensors_are_physical(arm):
    for jid in arm.joint_ids:
        eig = np.linalg.eigvalsh(arm.model.inertias[jid].inertia)
        assert np.all(eig > 0)
        assert eig[0] + eig[1] >= eig[2]          # triangle inequality


def test_forward_kinematics_matches_pinocchio(arm):
    q = random_q(arm, 50)
    tips = kinematics.tip_position(arm, q)
    frames = kinematics.transforms(arm, q)
    for qi, tip, frame in zip(q, tips, frames):
        pinocchio.forwardKinematics(arm.model, arm.data, qi)
        pinocchio.updateFramePlacements(arm.model, arm.data)
        placement = arm.data.oMf[arm.tip_frame_id]
        np.testing.assert_allclose(placement.translation[[0, 2]], tip, atol=1e-12)
        assert abs(placement.translation[1]) < 1e-12
        # the bucket tip frame's x-axis is the bucket x-axis at angle phi = theta1 + theta2 + theta3
        np.testing.assert_allclose(placement.rotation[[0, 2], 0], [np.cos(qi.sum()), np.sin(qi.sum())], atol=1e-12)
        for k, jid in enumerate(arm.joint_ids):
            np.testing.assert_allclose(arm.data.oMi[jid].homogeneous, frame[k], atol=1e-12)


def test_positive_angle_lifts_the_boom(arm):
    q0 = 0.5 * (arm.joint_lower + arm.joint_upper)
    up = q0 + np.array([1e-3, 0.0, 0.0])
    assert kinematics.tip_position(arm, up)[1] > kinematics.tip_position(arm, q0)[1]


def _edit(text, pattern, repl):
    new, n = re.subn(pattern, repl, text, count=1, flags=re.S)
    assert n == 1
    return new


def test_user_urdf_drives_the_kinematics(cfg):
    text = urdf_from_config(cfg)
    text = _edit(text, r'(<joint name="stick_joint".*?<origin xyz=")[^ ]+', r"\g<1>8.5")
    text = _edit(text, r'(<joint name="bucket_tip_joint".*?<origin xyz=")[^ ]+', r"\g<1>4.25")
    arm = Arm.from_urdf(text, cfg)
    assert arm.lengths[0] == 8.5 and arm.lengths[2] == 4.25
    q = random_q(arm, 20, seed=3)
    for qi, tip in zip(q, kinematics.tip_position(arm, q)):
        pinocchio.forwardKinematics(arm.model, arm.data, qi)
        pinocchio.updateFramePlacements(arm.model, arm.data)
        np.testing.assert_allclose(arm.data.oMf[arm.tip_frame_id].translation[[0, 2]], tip, atol=1e-12)


def test_urdf_file_path_is_accepted(cfg, tmp_path):
    path = write_urdf(cfg, tmp_path / "e.urdf")
    arm = Arm.from_urdf(path, cfg)
    np.testing.assert_array_equal(arm.lengths, Arm.from_config(cfg).lengths)


def test_plus_y_axis_is_normalised_to_the_same_mechanism(cfg, arm):
    text = urdf_from_config(cfg)
    lim = cfg.joints.stick_joint
    text = _edit(text, r'(<joint name="stick_joint".*?)<axis xyz="0 -1 0"/>\s*<limit lower="[^"]+" upper="[^"]+"',
                 rf'\g<1><axis xyz="0 1 0"/><limit lower="{-lim.upper_rad!r}" upper="{-lim.lower_rad!r}"')
    flipped = Arm.from_urdf(text, cfg)
    np.testing.assert_array_equal(flipped.joint_lower, arm.joint_lower)
    q = random_q(arm, 10)
    np.testing.assert_allclose(kinematics.tip_position(flipped, q), kinematics.tip_position(arm, q), atol=1e-12)


@pytest.mark.parametrize("pattern, repl, words", [
    (r'(<joint name="bucket_joint".*?<axis xyz=")0 -1 0', r"\g<1>1 0 0", "must be revolute about (0, -1, 0)"),
    (r'(<joint name="stick_joint".*?<origin xyz="[^"]+" rpy=")0.0 0.0 0.0', r"\g<1>0.0 0.3 0.0", "must not rotate"),
    (r'(<joint name="stick_joint".*?<origin xyz="[^ ]+ )0.0', r"\g<1>0.5", "x-axis"),
    (r'<joint name="boom_joint"', '<joint name="lift_joint"', "'boom_joint' not found"),
    (r'<link name="bucket_tip"/>.*?</joint>', "", "'bucket_tip'"),
    (r'(<joint name="bucket_joint" type=")revolute', r"\g<1>prismatic", "must be revolute"),
])
def test_non_planar_or_incomplete_urdf_is_rejected(cfg, pattern, repl, words):
    with pytest.raises(ValueError) as err:
        Arm.from_urdf(_edit(urdf_from_config(cfg), pattern, repl), cfg)
    assert words in str(err.value)


def test_malformed_urdf_is_a_clear_value_error(tmp_path):
    with pytest.raises(ValueError, match="malformed XML"):
        build_model("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match="expected <robot>"):
        build_model("<notarobot/>")
    with pytest.raises(ValueError, match="cannot read file"):
        build_model(tmp_path / "missing.urdf")


def test_arm_is_cheap_to_ship_and_rebuilds_on_unpickling(arm):
    clone = pickle.loads(pickle.dumps(arm))
    assert clone.urdf_text == arm.urdf_text
    q = random_q(arm, 5)
    np.testing.assert_array_equal(kinematics.tip_position(clone, q), kinematics.tip_position(arm, q))


def test_arm_arrays_are_read_only(arm):
    with pytest.raises(ValueError):
        arm.lengths[0] = 1.0
