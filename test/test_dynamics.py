"""Newton-Euler dynamics (dynamics.py): backends, pin-force invariants, external loads, pressures, power."""
import numpy as np
import pytest

from excavator_ros.model import cylinders, dynamics, kinematics
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


def _states(arm, n=25, seed=1):
    """Random states inside the central part of the joint ranges (cylinders far from dead centre)."""
    rng = np.random.default_rng(seed)
    mid = 0.5 * (arm.joint_lower + arm.joint_upper)
    half = 0.3 * (arm.joint_upper - arm.joint_lower)
    q = rng.uniform(mid - half, mid + half, (n, 3))
    return q, rng.normal(0.0, 0.4, (n, 3)), rng.normal(0.0, 1.0, (n, 3)), rng


def _loads(rng, n):
    return rng.normal(0.0, 2e5, (n, 2)), rng.uniform(0.0, 1.2e4, n)


@pytest.fixture(scope="module")
def solved(arm):
    q, qd, qdd, rng = _states(arm)
    tip, payload = _loads(rng, q.shape[0])
    results = {backend: dynamics.inverse_dynamics(arm, q, qd, qdd, tip, payload, backend=backend)
               for backend in dynamics.BACKENDS}
    return q, qd, qdd, tip, payload, results


def test_backends_agree(solved):
    *_, results = solved
    vec, pin = results["vectorized"], results["pinocchio"]
    np.testing.assert_allclose(vec.tau, pin.tau, rtol=1e-9, atol=1e-9 * np.abs(pin.tau).max())
    np.testing.assert_allclose(vec.cylinder_force, pin.cylinder_force, rtol=1e-9,
                               atol=1e-9 * np.abs(pin.cylinder_force).max())
    for name in dynamics.PIN_NAMES:
        scale = np.abs(pin.pin_force[name]).max()
        np.testing.assert_allclose(vec.pin_force[name], pin.pin_force[name], rtol=1e-9, atol=1e-9 * scale)


def test_cylinder_forces_reproduce_the_joint_torques(arm, solved):
    q, *_, results = solved
    ne = results["pinocchio"]
    np.testing.assert_allclose(np.einsum("nij,ni->nj", cylinders.jacobian(arm, q), ne.cylinder_force), ne.tau,
                               rtol=1e-10, atol=1e-6)


@pytest.mark.parametrize("backend", dynamics.BACKENDS)
def test_pins_carry_no_moment_about_their_axes(solved, backend):
    """A pin is a hinge about base_link y: my = 0 at the pin; planar, so fy = mx = mz = 0 too."""
    *_, results = solved
    ne = results[backend]
    scale = np.abs(ne.tau).max()
    for name in dynamics.PIN_NAMES:
        wrench = ne.pin_force[name]
        assert np.abs(wrench[:, 4]).max() < 1e-9 * scale, name
        assert np.abs(wrench[:, [1, 3, 5]]).max() < 1e-9 * scale, name
        assert np.abs(wrench[:, [0, 2]]).max() > 1e3          # the pins do carry force


def _cross(r, f):
    """Moment about -y (the joint sense) of a planar force f at lever r."""
    return r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]


@pytest.mark.parametrize("backend", dynamics.BACKENDS)
def test_each_body_balances_newton_euler(arm, solved, backend):
    """Eq. (3) for boom, stick and bucket: pin forces, cylinder forces, gravity and loads give m a and I alpha
    (centre-of-mass accelerations from kinematics.py, independent of the dynamics)."""
    q, qd, qdd, tip, payload, results = solved
    ne = results[backend]
    g = np.array([0.0, -arm.cfg.gravity_m_s2])
    pins = kinematics.joint_origins(arm, q)
    mounts = cylinders.mount_points(arm, q)
    alpha = np.cumsum(qdd, axis=-1)
    pin_forces = [ne.pin_force[name][:, [0, 2]] for name in dynamics.PIN_NAMES]
    for k, body in enumerate(arm.link_names):
        com = kinematics.point_position(arm, q, body, arm.coms[k])
        acc = kinematics.point_acceleration(arm, q, qd, qdd, body, arm.coms[k])
        forces = [(pins[:, k], pin_forces[k])]                          # (point, force) on this body
        if k < 2:
            forces.append((pins[:, k + 1], -pin_forces[k + 1]))        # reaction of the next pin
        for i, (name, spec) in enumerate(zip(arm.cylinder_names, arm.cylinder_specs)):
            p_from, p_to = mounts[name]
            push = ne.cylinder_force[:, i, None] * (p_to - p_from) / np.linalg.norm(p_to - p_from, axis=-1,
                                                                                       keepdims=True)
            if spec.to.body == body:
                forces.append((p_to, push))
            if spec.from_.body == body:
                forces.append((p_from, -push))
        if body == "bucket":
            forces.append((kinematics.tip_position(arm, q), tip))
            centroid = kinematics.point_position(arm, q, "bucket", arm.cfg.bucket.payload_centroid_xz_m)
            forces.append((centroid, payload[:, None] * g))
        total = sum(f for _, f in forces) + arm.masses[k] * g           # weight acts at the centre of mass
        moment = sum(_cross(p - com, f) for p, f in forces)
        scale = np.abs(pin_forces[k]).max()
        np.testing.assert_allclose(total, arm.masses[k] * acc, rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_allclose(moment, arm.inertias_yy[k] * alpha[:, k], rtol=1e-9, atol=1e-9 * scale)


def _finite_difference(function, q, step=1e-6):
    """Central differences d function / dq, (N, 2, 3)."""
    columns = []
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = step
        columns.append((function(q + dq) - function(q - dq)) / (2.0 * step))
    return np.stack(columns, axis=-1)


@pytest.mark.parametrize("backend", dynamics.BACKENDS)
def test_external_loads_do_virtual_work(arm, backend):
    """Adding a tip force F changes tau by -J_tip^T F and a payload m by +m g dz/dq (finite differences)."""
    q, qd, qdd, rng = _states(arm, n=8, seed=21)
    tip, payload = _loads(rng, 8)
    bare = dynamics.inverse_dynamics(arm, q, qd, qdd, backend=backend).tau
    with_tip = dynamics.inverse_dynamics(arm, q, qd, qdd, tip_force=tip, backend=backend).tau
    with_payload = dynamics.inverse_dynamics(arm, q, qd, qdd, payload_mass=payload, backend=backend).tau
    tip_jac = _finite_difference(lambda x: kinematics.tip_position(arm, x), q)
    centroid = arm.cfg.bucket.payload_centroid_xz_m
    centroid_jac = _finite_difference(lambda x: kinematics.point_position(arm, x, "bucket", centroid), q)
    expected_tip = -np.einsum("nij,ni->nj", tip_jac, tip)
    expected_payload = payload[:, None] * arm.cfg.gravity_m_s2 * centroid_jac[:, 1, :]
    np.testing.assert_allclose(with_tip - bare, expected_tip, rtol=1e-6, atol=1e-6 * np.abs(expected_tip).max())
    np.testing.assert_allclose(with_payload - bare, expected_payload, rtol=1e-6,
                               atol=1e-6 * np.abs(expected_payload).max())


@pytest.mark.parametrize("backend", dynamics.BACKENDS)
def test_forward_dynamics_inverts_inverse_dynamics(arm, solved, backend):
    q, qd, qdd, tip, payload, results = solved
    back = dynamics.forward_dynamics(arm, q, qd, results["pinocchio"].cylinder_force, tip, payload, backend=backend)
    np.testing.assert_allclose(back, qdd, rtol=1e-8, atol=1e-8)


def test_single_sample_keeps_its_shape(arm, solved):
    q, qd, qdd, tip, payload, results = solved
    for backend in dynamics.BACKENDS:
        one = dynamics.inverse_dynamics(arm, q[3], qd[3], qdd[3], tip[3], payload[3], backend=backend)
        assert one.tau.shape == (3,) and one.pin_force["B"].shape == (6,)
        np.testing.assert_allclose(one.tau, results[backend].tau[3], rtol=1e-12)
        np.testing.assert_allclose(one.pin_force["B"], results[backend].pin_force["B"][3], rtol=1e-12, atol=1e-6)
        qdd_one = dynamics.forward_dynamics(arm, q[3], qd[3], one.cylinder_force, tip[3], payload[3], backend=backend)
        assert qdd_one.shape == (3,)
        np.testing.assert_allclose(qdd_one, qdd[3], rtol=1e-8, atol=1e-8)


def test_chamber_pressures_use_head_side_pushing_and_annulus_pulling(arm):
    specs = arm.cylinder_specs
    head = np.array([s.count * np.pi * s.bore_m ** 2 / 4 for s in specs])
    annulus = np.array([s.count * np.pi * (s.bore_m ** 2 - s.rod_m ** 2) / 4 for s in specs])
    force = np.array([[1e6, -2e5, 3e5], [-1e6, 2e5, -3e5]])
    pressure = dynamics.chamber_pressures(arm, force)
    np.testing.assert_allclose(pressure[0] * np.where(force[0] > 0, head, annulus), np.abs(force[0]), rtol=1e-12)
    np.testing.assert_allclose(pressure[1] * np.where(force[1] > 0, head, annulus), np.abs(force[1]), rtol=1e-12)
    assert np.all(pressure > 0.0)


def test_power_and_energy(arm):
    t = np.linspace(0.0, 2.0, 201)
    force = np.column_stack((np.full(201, 1e6), np.full(201, -2e5), 1e5 * t))
    rate = np.column_stack((np.full(201, 0.1), np.full(201, 0.05), np.full(201, -0.2)))
    power = dynamics.power(force, rate)
    np.testing.assert_allclose(power, np.abs(force * rate), rtol=1e-15)
    np.testing.assert_allclose(dynamics.total_power(power), power.sum(axis=1), rtol=1e-15)
    energy = dynamics.energy(t, power)
    # exact integrals: constant powers and a linear one (the trapezoid rule is exact for both)
    np.testing.assert_allclose(energy[:, 0], 1e5 * t, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(energy[:, 2], 0.5 * 2e4 * t ** 2, rtol=1e-12, atol=1e-9)


def test_unknown_backend_is_named(arm):
    with pytest.raises(ValueError, match="backend = 'mujoco'"):
        dynamics.inverse_dynamics(arm, np.zeros(3), np.zeros(3), np.zeros(3), backend="mujoco")

