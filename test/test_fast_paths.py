"""The fast paths against their references (issue 6: faster without changing a result).

* the vectorised Newton-Euler backend on the shared Chain against Pinocchio's RNEA on the paper paths;
* ``mixed`` on the displacement's CylinderMap against ``mixed`` solving the cylinder lengths again;
* the scalar Chain (plain floats, ``math``) against the batch Chain (numpy);
* the force condition's plain-float RK4 stepper against an RK4 on the batch forward dynamics;
* the plain-float soil step against ``soil.resistance`` of the whole path;
* the path derivatives read from the spline coefficients against evaluating the spline;
* ``piecewise_linear`` against ``np.interp``.
"""
from __future__ import annotations

import numpy as np
import pytest

from excavator_ros.model import conditions, cylinders, dynamics, kinematics, pipeline, soil, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config

RTOL = 1e-12           # "identical": round-off of a different but exact formulation


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


@pytest.fixture(scope="module", params=trajectories.PROFILES)
def dig(arm, request):
    return pipeline.run_dig(arm, request.param)


def close(actual, reference, rtol=RTOL):
    """Agreement relative to the largest |reference| of the series."""
    np.testing.assert_allclose(actual, reference, rtol=0.0, atol=rtol * max(np.abs(reference).max(), 1e-300))


def test_vectorized_dynamics_equals_rnea_on_the_paper_paths(arm, dig):
    load = conditions.TipLoad(dig.digging_force_xz, dig.payload_mass)
    reference = conditions.mixed(arm, dig.t, dig.c, dig.cd, dig.cdd, load, backend="pinocchio")
    close(dig.tau, reference.tau)
    close(dig.cylinder_force, reference.cylinder_force)
    for name in dynamics.PIN_NAMES:
        close(dig.pin_force[name], reference.pin_force[name])
    close(dig.energy, reference.energy)


def test_mixed_on_the_displacement_map_equals_solving_the_lengths_again(arm, dig):
    load = conditions.TipLoad(dig.digging_force_xz, dig.payload_mass)
    again = conditions.mixed(arm, dig.t, dig.c, dig.cd, dig.cdd, load)
    for name in ("q", "qd", "qdd", "tau", "cylinder_force", "tip_xz", "total_power"):
        close(getattr(dig, name), getattr(again, name))
    close(dig.tip_xz, kinematics.tip_position(arm, again.q))


def test_mixed_refuses_a_map_of_another_motion(arm, dig):
    motion, cylinder_map = conditions.displacement_map(arm, dig.commanded)
    shifted = motion.c.copy()
    shifted[10, 1] += 1e-3
    with pytest.raises(ValueError, match="cylinder_map"):
        conditions.mixed(arm, dig.t, shifted, motion.cd, motion.cdd, cylinder_map=cylinder_map)


def _states(arm, n, seed):
    rng = np.random.default_rng(seed)
    mid, half = 0.5 * (arm.joint_lower + arm.joint_upper), 0.3 * (arm.joint_upper - arm.joint_lower)
    return (rng.uniform(mid - half, mid + half, (n, 3)), rng.normal(0.0, 0.4, (n, 3)), rng.normal(0.0, 1.0, (n, 3)),
            rng)


def test_scalar_chain_equals_the_batch_chain(arm):
    q, qd, qdd, rng = _states(arm, 20, seed=3)
    batch = cylinders.CylinderMap(arm, kinematics.Chain(arm, q).set_motion(qd, qdd))
    local = arm.cfg.bucket.payload_centroid_xz_m
    for k in range(q.shape[0]):
        chain = kinematics.Chain(arm, q[k].tolist()).set_motion(qd[k].tolist(), qdd[k].tolist())
        assert all(type(c) is float for c in chain.cos[1:])              # the math path, not numpy
        scalar = cylinders.CylinderMap(arm, chain)
        for body in (1, 2, 3):
            for method in ("point", "point_velocity", "point_acceleration"):
                close(getattr(chain, method)(body, local), [c[k] for c in getattr(batch.chain, method)(body, local)])
        close(scalar.length, [c[k] for c in batch.length])
        close(scalar.rates(), [c[k] for c in batch.rates()])
        close(scalar.accelerations(), [c[k] for c in batch.accelerations()])
        rows = kinematics.stack_matrix(batch.jacobian_rows(), batch.chain.shape)[k]
        close(kinematics.stack_matrix(scalar.jacobian_rows(), ()), rows)


def test_structural_zeros_are_exact(arm):
    q, _, _, _ = _states(arm, 50, seed=4)
    jac = cylinders.jacobian(arm, q)
    # the boom cylinder (base -> boom) does not see the stick or the bucket, nor the stick cylinder the boom
    # or the bucket, nor the bucket cylinder (boom -> bucket) the boom; finite differences agree
    for i, j in ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0)):
        assert np.all(jac[:, i, j] == 0.0)
        dq = np.zeros(3)
        dq[j] = 1e-6
        fd = (cylinders.lengths(arm, q + dq) - cylinders.lengths(arm, q - dq))[:, i] / 2e-6
        assert np.abs(fd).max() < 1e-8
    assert np.all(jac[:, [0, 1, 2, 2], [0, 1, 1, 2]] != 0.0)


def test_sample_forward_dynamics_equals_the_batch_and_kane(arm):
    q, qd, _, rng = _states(arm, 12, seed=5)
    force = rng.normal(0.0, 2e6, (12, 3))
    tip, payload = rng.normal(0.0, 2e5, (12, 2)), rng.uniform(0.0, 1.2e4, 12)
    batch = dynamics.forward_dynamics(arm, q, qd, force, tip, payload)
    kane = dynamics.forward_dynamics(arm, q, qd, force, tip, payload, backend="vectorized")
    scalar = [dynamics.forward_dynamics_sample(arm, cylinders.CylinderMap(arm, kinematics.Chain(arm, q[k].tolist())),
                                               qd[k].tolist(), force[k].tolist(), tip[k].tolist(), float(payload[k]))
              for k in range(12)]
    close(np.array(scalar), batch)
    close(np.array(scalar), kane, rtol=1e-9)


def _reference_rk4(arm, t, force, q0, qd0, load: conditions.TipLoad, dt):
    """RK4 with numpy arrays on the batch forward dynamics and np.interp (the formulation before the fast path)."""
    def acceleration(time, q, qd):
        tip = np.array([np.interp(time, t, column) for column in load.force_xz.T])
        applied = np.array([np.interp(time, t, column) for column in force.T])
        return dynamics.forward_dynamics(arm, q, qd, applied, tip, np.interp(time, t, load.payload_mass))

    q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
    out = [q]
    for k in range(t.size - 1):
        steps = max(1, int(np.ceil((t[k + 1] - t[k]) / dt - 1e-9)))
        edges = np.linspace(t[k], t[k + 1], steps + 1)
        for start, end in zip(edges[:-1], edges[1:]):
            h = end - start
            k1q, k1v = qd, acceleration(start, q, qd)
            k2q, k2v = qd + 0.5 * h * k1v, acceleration(start + 0.5 * h, q + 0.5 * h * k1q, qd + 0.5 * h * k1v)
            k3q, k3v = qd + 0.5 * h * k2v, acceleration(start + 0.5 * h, q + 0.5 * h * k2q, qd + 0.5 * h * k2v)
            k4q, k4v = qd + h * k3v, acceleration(start + h, q + h * k3q, qd + h * k3v)
            q, qd = (q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q), qd + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
        out.append(q)
    return np.array(out)


def test_scalar_force_stepper_equals_an_rk4_on_the_batch_dynamics(arm):
    dig = pipeline.run_dig(arm, "medium")
    n = 41                                            # 40 ms at 1 kHz outputs, RK4 steps of 0.5 ms
    t = dig.t[1000:1000 + n] - dig.t[1000]
    load = conditions.TipLoad(dig.digging_force_xz[1000:1000 + n], dig.payload_mass[1000:1000 + n])
    force = dig.cylinder_force[1000:1000 + n] * 1.01    # a little off the mixed forces: the arm accelerates
    run = conditions.force(arm, t, force, dig.q[1000], dig.qd[1000], conditions.prescribed_load(t, load), dt=5e-4)
    reference = _reference_rk4(arm, t, force, dig.q[1000], dig.qd[1000], load, 5e-4)
    assert np.abs(run.q - dig.q[1000:1000 + n]).max() > 1e-7     # it departed from the mixed run
    close(run.q - run.q[0], reference - reference[0], rtol=1e-9)


def test_soil_coupled_load_as_a_function_equals_its_scalar_form(arm):
    dig = pipeline.run_dig(arm, "shallow")
    coupled, scalar = conditions.SoilCoupledLoad(arm), soil.SoilState(arm.cfg)
    for k in range(0, 3000, 7):
        tip, mass = coupled(dig.t[k], dig.q[k], dig.qd[k])
        coupled.commit(dig.t[k], dig.q[k], dig.qd[k])
        x, z = dig.tip_xz[k]
        expected, expected_mass = scalar.load_at(float(x), float(z), float(dig.q[k].sum()), commit=True)
        close(tip, np.array(expected), rtol=1e-9)
        assert mass == pytest.approx(expected_mass, rel=1e-9, abs=1e-9)
    assert mass > 0.0


def test_scalar_soil_steps_equal_the_whole_path(arm):
    path = trajectories.paper_path(arm.cfg, "deep")
    whole = soil.resistance(arm.cfg, path.t, path.xz, path.derivatives().vel, path.phi)
    state = soil.SoilState(arm.cfg)
    stepped = [state.load_at(float(x), float(z), float(p), commit=True) for (x, z), p in zip(path.xz, path.phi)]
    close(np.array([force for force, _ in stepped]), whole.force_xz)
    close(np.array([mass for _, mass in stepped]), whole.payload_mass)
    assert whole.payload_mass[-1] > 0.0


def test_path_derivatives_are_the_spline_at_its_knots(arm):
    rng = np.random.default_rng(6)
    paths = [trajectories.paper_path(arm.cfg, profile) for profile in trajectories.PROFILES]
    paths.append(trajectories.TipPath(np.cumsum(rng.uniform(0.01, 0.1, 40)), rng.normal(size=(40, 2)),
                                      rng.normal(size=40)))
    for path in paths:
        spline = trajectories.spline(path.t, np.column_stack((path.xz, path.phi)))
        first, second = spline(path.t, 1), spline(path.t, 2)
        vel, acc, phid, phidd = path.derivatives()
        for got, expected in ((vel, first[:, :2]), (acc, second[:, :2]), (phid, first[:, 2]), (phidd, second[:, 2])):
            np.testing.assert_array_equal(got, expected)


def test_piecewise_linear_is_np_interp():
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.001, 0.01, 200))
    values = rng.normal(size=(200, 3))
    at = conditions.piecewise_linear(t, values)
    times = np.concatenate((t, rng.uniform(t[0] - 0.1, t[-1] + 0.1, 500)))
    for time in times:
        np.testing.assert_array_equal(at(float(time)), [np.interp(time, t, column) for column in values.T])
