"""The closed forms of the offline dig (issue 6) against the general formulations they replace.

* the inverse's Chain (link cosines and sines from the triangle, link rates by Cramer's rule on the
  segments) against a Chain built afresh from q, qd, qdd and against solving the tip Jacobian;
* the cylinder rates ``J_c qd`` and accelerations ``J_c qdd + beta`` (beta from the motion seen from the
  cylinder's earlier body) against the point-velocity form ``d . dd / c`` of eqs. (13)-(15), on the
  configured mounts and on every cylinder mounted the other way round;
* the triangular solves against numpy; the column-wise wrap against ``wrap_to_limits``;
* eq. (4)'s direction without trigonometry against the angles, at rest too;
* the pins' moment about their axes: exactly zero on the vectorised backend, round-off on Pinocchio's.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from excavator_ros.model import cylinders, dynamics, kinematics, soil, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config

RTOL = 1e-12           # "identical": round-off of a different but exact formulation


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


@pytest.fixture(scope="module")
def reversed_arm(arm):
    """The same arm with every cylinder's ``from`` and ``to`` ends swapped (the same mechanism)."""
    cfg = arm.cfg
    swapped = {name: replace(spec, from_=spec.to, to=spec.from_)
               for name, spec in zip(arm.cylinder_names, arm.cylinder_specs)}
    return Arm(replace(cfg, cylinders=replace(cfg.cylinders, **swapped)), arm.urdf_text)


def close(actual, reference, rtol=RTOL):
    """Agreement relative to the largest |reference| of the series."""
    actual, reference = np.asarray(actual, dtype=float), np.asarray(reference, dtype=float)
    np.testing.assert_allclose(actual, reference, rtol=0.0, atol=rtol * max(np.abs(reference).max(), 1e-300))


def _states(arm, n, seed):
    rng = np.random.default_rng(seed)
    mid, half = 0.5 * (arm.joint_lower + arm.joint_upper), 0.45 * (arm.joint_upper - arm.joint_lower)
    return rng.uniform(mid - half, mid + half, (n, 3)), rng.normal(0.0, 0.5, (n, 3)), rng.normal(0.0, 1.0, (n, 3))


def _tip_motion(arm, q, qd, qdd):
    return (kinematics.tip_position(arm, q), kinematics.tip_velocity(arm, q, qd),
            kinematics.tip_acceleration(arm, q, qd, qdd), q.sum(axis=1), qd.sum(axis=1), qdd.sum(axis=1))


def _columns(columns, n):
    """Columns (arrays, floats or ZERO) as one array (len(columns), n)."""
    return np.array([np.broadcast_to(0.0 if c is kinematics.ZERO else c, (n,)) for c in columns])


def test_the_inverse_chain_is_the_chain_of_its_motion(arm):
    q, qd, qdd = _states(arm, 400, seed=1)
    xz, vel, acc, phi, phid, phidd = _tip_motion(arm, q, qd, qdd)
    q_ik, chain = kinematics.inverse_motion_chain(arm, xz, vel, acc, phi, phid, phidd)
    fresh = kinematics.Chain(arm, q_ik).set_motion(chain.motion_arrays()[1], chain.motion_arrays()[2])
    n = q.shape[0]
    for name in ("cos", "sin", "rate", "rate_squared", "accel"):
        close(_columns(getattr(chain, name)[1:], n), _columns(getattr(fresh, name)[1:], n))
    for name in ("origin", "segment", "origin_acceleration", "origin_velocity"):
        for mine, theirs in zip(getattr(chain, name)[1:], getattr(fresh, name)[1:]):
            close(_columns(mine, n), _columns(theirs, n))
    close(chain.angle[3], phi)
    close(q_ik, q)


def test_the_inverse_rates_solve_the_tip_jacobian(arm):
    q, qd, qdd = _states(arm, 400, seed=2)
    xz, vel, acc, phi, phid, phidd = _tip_motion(arm, q, qd, qdd)
    q_ik, qd_ik, qdd_ik = kinematics.inverse_motion(arm, xz, vel, acc, phi, phid, phidd)
    jacobian = kinematics.tip_jacobian(arm, q_ik)                       # d[x, z, phi]/dq
    reference_qd = np.linalg.solve(jacobian, np.column_stack((vel, phid))[..., None])[..., 0]
    bias = kinematics.tip_acceleration(arm, q_ik, reference_qd, np.zeros_like(q))     # Jdot qd
    reference_qdd = np.linalg.solve(jacobian, np.column_stack((acc - bias, phidd))[..., None])[..., 0]
    close(qd_ik, reference_qd, 1e-11)
    close(qdd_ik, reference_qdd, 1e-11)
    close(qd_ik, qd, 1e-11)
    close(qdd_ik, qdd, 1e-11)


def _point_motion_reference(arm, q, qd, qdd):
    """c, cd, cdd by eqs. (13)-(15) from the mounts' positions, velocities and accelerations (eqs. 12, 16, 17)."""
    chain = kinematics.Chain(arm, q).set_motion(qd, qdd)
    shape = q.shape[:1]
    out = []
    for spec in arm.cylinder_specs:
        ends = []
        for mount in (spec.from_, spec.to):
            body, local = kinematics.body_index(mount.body), tuple(mount.xz_m)
            ends.append([np.broadcast_to(np.array(f(body, local), dtype=float), (2,) + shape)
                         for f in (chain.point, chain.point_velocity, chain.point_acceleration)]
                        if body else [np.broadcast_to(np.array(local, dtype=float)[:, None], (2,) + shape),
                                      np.zeros((2,) + shape), np.zeros((2,) + shape)])
        d, dd, ddd = (to - frm for frm, to in zip(*ends))
        c = np.sqrt((d * d).sum(axis=0))
        cd = (d * dd).sum(axis=0) / c
        out.append((c, cd, ((dd * dd).sum(axis=0) + (d * ddd).sum(axis=0) - cd * cd) / c))
    return [np.stack(values, axis=-1) for values in zip(*out)]


@pytest.mark.parametrize("which", ["configured", "reversed"])
def test_cylinder_motion_is_the_motion_of_the_mounts(arm, reversed_arm, which):
    mounted = arm if which == "configured" else reversed_arm
    q, qd, qdd = _states(arm, 400, seed=3)
    c, cd, cdd = _point_motion_reference(mounted, q, qd, qdd)
    close(cylinders.lengths(mounted, q), c)
    close(cylinders.rates(mounted, q, qd), cd)
    close(cylinders.accelerations(mounted, q, qd, qdd), cdd, 1e-11)
    close(cylinders.bias(mounted, q, qd), _point_motion_reference(mounted, q, qd, np.zeros_like(qdd))[2], 1e-11)
    close(cylinders.jacobian(mounted, q), cylinders.jacobian(arm, q))          # the same mechanism
    ends = cylinders.mount_points(mounted, q)
    for name, (p_from, p_to) in ends.items():
        close(np.linalg.norm(p_to - p_from, axis=-1), c[:, mounted.cylinder_names.index(name)])


def test_reversed_mounts_give_the_same_dig(arm, reversed_arm):
    from excavator_ros.model import pipeline
    one, other = pipeline.run_dig(arm, "deep"), pipeline.run_dig(reversed_arm, "deep")
    for name in ("c", "cd", "cdd", "tau", "cylinder_force", "total_power"):
        close(getattr(other, name), getattr(one, name), 1e-11)
    for pin in dynamics.PIN_NAMES:
        close(other.pin_force[pin], one.pin_force[pin], 1e-11)


@pytest.mark.parametrize("transposed", [False, True])
def test_triangular_solve_is_numpys(transposed):
    rng = np.random.default_rng(4)
    n = 50
    lower = np.tril(rng.normal(size=(n, 3, 3))) + 3.0 * np.eye(3)
    rhs = rng.normal(size=(n, 3))
    rows = [[lower[:, i, j] if j <= i else kinematics.ZERO for j in range(3)] for i in range(3)]
    matrix = np.swapaxes(lower, 1, 2) if transposed else lower
    reference = np.linalg.solve(matrix, rhs[..., None])[..., 0]
    out = np.empty((n, 3))
    x = kinematics.solve_lower_triangular(rows, [rhs[:, k] for k in range(3)], transposed=transposed, out=out)
    close(out, reference)
    close(np.stack(x, axis=-1), reference)
    scalar_rows = [[float(lower[0, i, j]) if j <= i else kinematics.ZERO for j in range(3)] for i in range(3)]
    close(kinematics.solve_lower_triangular(scalar_rows, rhs[0].tolist(), transposed=transposed), reference[0])


def test_the_inverse_wraps_like_wrap_to_limits(arm):
    q, _, _ = _states(arm, 300, seed=5)
    shifted = q + 2.0 * np.pi * np.random.default_rng(6).integers(-2, 3, q.shape)
    wrapped = shifted.copy()
    kinematics._wrap_and_check_limits(arm, wrapped, lambda i: f"point {i}")
    close(wrapped, kinematics.wrap_to_limits(arm, shifted))
    close(wrapped, q)
    inside = q.copy()
    kinematics._wrap_and_check_limits(arm, inside, lambda i: f"point {i}")
    np.testing.assert_array_equal(inside, q)                         # inside the limits: untouched
    outside = q.copy()
    outside[17, 1] = arm.joint_upper[1] + 0.1
    with pytest.raises(kinematics.ReachError, match="stick_joint") as error:
        kinematics._wrap_and_check_limits(arm, outside, lambda i: f"point {i}")
    assert error.value.index == 17 and error.value.reason == "joint limit"


def _trig_reference(cfg, load, tip_vel):
    """force_xz, tangential and normal of eq. (4) written with the angles (the formulation before)."""
    bottom = load.bottom_angle
    speed_squared = (tip_vel * tip_vel).sum(axis=1)
    digging = np.where(speed_squared > 0.0, np.arctan2(tip_vel[:, 1], tip_vel[:, 0]), bottom)
    force = -load.resistance[:, None] * np.stack((np.cos(bottom), np.sin(bottom)), axis=-1)
    return digging, force, load.resistance * np.cos(bottom - digging), load.resistance * np.sin(bottom - digging)


@pytest.mark.parametrize("at_rest", [False, True])
def test_eq4_direction_without_trigonometry(arm, at_rest):
    cfg = arm.cfg
    path = trajectories.paper_path(cfg, "deep")
    vel = np.array(path.derivatives().vel)
    if at_rest:
        vel[::7] = 0.0                                                # the tip at rest now and then
    given = soil.resistance(cfg, path.t, path.xz, vel, path.phi, phi_cos_sin=(np.cos(path.phi), np.sin(path.phi)))
    computed = soil.resistance(cfg, path.t, path.xz, vel, path.phi)
    digging, force, tangential, normal = _trig_reference(cfg, computed, vel)
    assert computed.resistance.max() > 0.0
    for load in (given, computed):
        close(load.digging_angle, digging)
        close(load.force_xz, force)
        close(load.tangential, tangential)
        close(load.normal, normal, 1e-12 * np.abs(tangential).max() / max(np.abs(normal).max(), 1e-300))
    if at_rest:
        np.testing.assert_array_equal(computed.digging_angle[::7], computed.bottom_angle[::7])
        np.testing.assert_array_equal(computed.tangential[::7], computed.resistance[::7])
        np.testing.assert_array_equal(computed.normal[::7], 0.0)


def test_vectorized_pins_have_no_moment_and_pinocchios_only_round_off(arm):
    q, qd, qdd = _states(arm, 60, seed=8)
    rng = np.random.default_rng(9)
    tip, payload = rng.normal(0.0, 2e5, (60, 2)), rng.uniform(0.0, 1.2e4, 60)
    vectorized = dynamics.inverse_dynamics(arm, q, qd, qdd, tip, payload)
    reference = dynamics.inverse_dynamics(arm, q, qd, qdd, tip, payload, backend="pinocchio")
    for name in dynamics.PIN_NAMES:
        np.testing.assert_array_equal(vectorized.pin_force[name][:, [1, 3, 4, 5]], 0.0)
        close(vectorized.pin_force[name], reference.pin_force[name], 1e-11)
    # the crossing cylinders' moments about each pin are -F_i dc_i/dq_j: they sum to -tau_j
    crossing = dynamics.crossing_cylinder_wrenches(arm, q, reference.cylinder_force)
    close(crossing[:, :, 4], -reference.tau, 1e-11)
