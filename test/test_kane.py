"""Kane's method (kane.py) against Pinocchio (RNEA, CRBA, ABA) and the static eqs. (23)-(25)."""
import dataclasses

import numpy as np
import pinocchio
import pytest
import sympy as sp

from excavator_ros.model import cylinders, kane, kinematics
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


@pytest.fixture(scope="module")
def params(arm):
    return kane.KaneParameters.from_arm(arm)


def _states(arm, n=40, seed=3):
    rng = np.random.default_rng(seed)
    q = rng.uniform(arm.joint_lower, arm.joint_upper, (n, 3))
    return q, rng.normal(0.0, 0.6, (n, 3)), rng.normal(0.0, 1.5, (n, 3)), rng


def _rnea_reference(arm, q, qd, qdd, tip_force, payload_mass):
    """Pinocchio RNEA with the loads as fext, written here independently of dynamics.py."""
    model, data = arm.model, arm.data
    bucket = arm.joint_ids[2]
    tip_local = model.frames[arm.tip_frame_id].placement.translation
    centroid = np.array([arm.cfg.bucket.payload_centroid_xz_m[0], 0.0, arm.cfg.bucket.payload_centroid_xz_m[1]])
    out = []
    for k in range(q.shape[0]):
        pinocchio.forwardKinematics(model, data, q[k])
        to_local = data.oMi[bucket].rotation.T
        tip = to_local @ np.array([tip_force[k, 0], 0.0, tip_force[k, 1]])
        weight = to_local @ np.array([0.0, 0.0, -payload_mass[k] * arm.cfg.gravity_m_s2])
        fext = pinocchio.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pinocchio.Force.Zero())
        fext[bucket] = pinocchio.Force(tip + weight, np.cross(tip_local, tip) + np.cross(centroid, weight))
        out.append(pinocchio.rnea(model, data, q[k], qd[k], qdd[k], fext).copy())
    return np.array(out)


def test_kane_equals_newton_euler_with_loads(arm, params):
    q, qd, qdd, rng = _states(arm)
    tip_force = rng.normal(0.0, 3e5, (q.shape[0], 2))
    payload = rng.uniform(0.0, 1.2e4, q.shape[0])
    tau_kane = kane.inverse_dynamics(params, q, qd, qdd, tip_force, payload)
    tau_rnea = _rnea_reference(arm, q, qd, qdd, tip_force, payload)
    np.testing.assert_allclose(tau_kane, tau_rnea, rtol=1e-8, atol=1e-8 * np.abs(tau_rnea).max())


def test_kane_equals_newton_euler_without_loads_single_sample(arm, params):
    q, qd, qdd, _ = _states(arm, n=1, seed=9)
    tau = kane.inverse_dynamics(params, q[0], qd[0], qdd[0])
    assert tau.shape == (3,)
    reference = pinocchio.rnea(arm.model, arm.data, q[0], qd[0], qdd[0])
    np.testing.assert_allclose(tau, reference, rtol=1e-8, atol=1e-8 * np.abs(reference).max())


def test_kane_mass_matrix_equals_crba(arm, params):
    q, _, _, _ = _states(arm, n=20, seed=5)
    mass = kane.mass_matrix(params, q)
    for k in range(q.shape[0]):
        crba = pinocchio.crba(arm.model, arm.data, q[k])
        crba = np.triu(crba) + np.triu(crba, 1).T
        np.testing.assert_allclose(mass[k], crba, rtol=1e-10, atol=1e-10 * np.abs(crba).max())


def test_parameters_are_arguments_not_rederived(arm, params):
    """A heavier bucket through the parameters matches Pinocchio on a model built with that bucket."""
    heavy_cfg = load_config(overrides={"links.bucket.mass_kg": 2.0 * arm.cfg.links.bucket.mass_kg})
    heavy_arm = Arm.from_config(heavy_cfg)
    heavy = dataclasses.replace(params, masses=(params.masses[0], params.masses[1], 2.0 * params.masses[2]))
    q, qd, qdd, _ = _states(arm, n=5, seed=11)
    before = kane.derivation.cache_info().misses
    tau = kane.inverse_dynamics(heavy, q, qd, qdd)
    assert kane.derivation.cache_info().misses == before
    reference = np.array([pinocchio.rnea(heavy_arm.model, heavy_arm.data, *s) for s in zip(q, qd, qdd)])
    np.testing.assert_allclose(tau, reference, rtol=1e-8, atol=1e-8 * np.abs(reference).max())
    assert not np.allclose(tau, kane.inverse_dynamics(params, q, qd, qdd))


def test_kane_forward_dynamics_equals_aba(arm, params):
    q, qd, _, rng = _states(arm, n=10, seed=13)
    tau = rng.normal(0.0, 1e6, (10, 3))
    qdd = kane.forward_dynamics(params, q, qd, tau)
    reference = np.array([pinocchio.aba(arm.model, arm.data, *s) for s in zip(q, qd, tau)])
    np.testing.assert_allclose(qdd, reference, rtol=1e-8, atol=1e-9)


def test_centre_of_mass_accelerations_match_kinematics_and_pinocchio(arm, params):
    q, qd, qdd, _ = _states(arm, n=10, seed=17)
    _, com_acc = kane.inverse_dynamics_with_accelerations(params, q, qd, qdd)
    for j, body in enumerate(arm.link_names):
        reference = kinematics.point_acceleration(arm, q, qd, qdd, body, arm.coms[j])
        np.testing.assert_allclose(com_acc[:, j], reference, rtol=1e-10, atol=1e-10)
    masses = np.asarray(params.masses)
    for k in range(q.shape[0]):
        pinocchio.centerOfMass(arm.model, arm.data, q[k], qd[k], qdd[k])
        whole = np.sum(masses[:, None] * com_acc[k], axis=0) / masses.sum()
        np.testing.assert_allclose(whole, arm.data.acom[0][[0, 2]], rtol=1e-10, atol=1e-10)


def test_static_equations_equal_rnea_at_rest(arm, params):
    """Eqs. (23)-(25) (corrected) against RNEA with zero velocity and acceleration, loaded and unloaded."""
    q, _, _, rng = _states(arm, n=30, seed=19)
    zero = np.zeros_like(q)
    tip_force = rng.normal(0.0, 3e5, (30, 2))
    payload = rng.uniform(0.0, 1.2e4, 30)
    for force, mass in ((None, None), (tip_force, payload)):
        tau_static = kane.static_torques(arm, q, force, mass)
        reference = _rnea_reference(arm, q, zero, zero, np.zeros((30, 2)) if force is None else force,
                                    np.zeros(30) if mass is None else mass)
        np.testing.assert_allclose(tau_static, reference, rtol=1e-10, atol=1e-10 * np.abs(reference).max())
    forces = kane.static_cylinder_forces(arm, q, tip_force, payload)
    jac = cylinders.jacobian(arm, q)
    np.testing.assert_allclose(np.einsum("nij,ni->nj", jac, forces), kane.static_torques(arm, q, tip_force, payload),
                               rtol=1e-10, atol=1e-6)
    # triangular structure of eqs. (23)-(25): T3 from eq. (25) alone
    t3 = kane.static_torques(arm, q, tip_force, payload)[:, 2] / jac[:, 2, 2]
    np.testing.assert_allclose(forces[:, 2], t3, rtol=1e-12)


def test_derivation_is_cached(params, arm):
    first = kane.derivation()
    assert kane.derivation() is first


def test_symbolic_torques_are_linear_in_the_accelerations_with_the_mass_matrix():
    """Structure of eq. (18): d tau / d qdd = M(q), symmetric, and tau has no qdd left after removing M qdd."""
    d = kane.derivation()
    mass = d.mass_matrix
    assert sp.simplify(d.tau.jacobian(d.ud) - mass) == sp.zeros(3, 3)
    assert sp.simplify(mass - mass.T) == sp.zeros(3, 3)
    remainder = sp.expand(d.tau - mass * sp.Matrix(d.ud))
    assert all(not entry.has(*d.ud) for entry in remainder)
