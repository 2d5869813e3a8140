"""Newton-Euler dynamics of the arm (paper eqs. 1-3), cylinder and pin forces, pressures, power (eqs. 5-6).

Two interchangeable backends compute the same quantities:

``backend="pinocchio"``
    Pinocchio's recursive Newton-Euler algorithm on the URDF, one sample at a time: the forward pass is
    eq. (1) (velocities and accelerations from boom to bucket, with the stick's own angular velocity in the
    last term, NOTES.md), eq. (2) gives each body's inertial wrench and the backward pass is the balance
    eq. (3). ``data.f[joint]`` is then the spatial force the parent transmits to the child *subtree* through
    the joint, in the joint's local frame about the joint origin; it includes the actuation.
``backend="vectorized"`` (default)
    The same quantities over a whole trajectory at once, as columns on one ``kinematics.Chain`` (the pins, link
    angles and their cosines and sines computed once, shared with the cylinder maps): the forward pass of
    eq. (1) gives each centre-of-mass acceleration a_k (the eq. 17 form) and angular acceleration alpha_k, eq.
    (2) the inertial wrench ``m_k (a_k - g)``, ``I_k alpha_k``, and the backward pass of eq. (3) sums them from
    the bucket down: ``f_C = m3 (a3 - g) - F_tip - m_p g``, ``f_B = f_C + m2 (a2 - g)``, ``f_A = f_B + m1 (a1 -
    g)``, with the moments about each pin, whose axis component is the joint torque. Kane's equations
    (``kane``, eq. 18) derive the same torques independently; the tests hold the three formulations together.

Cylinders. ``tau = J_c^T F`` with ``J_c = dc/dq`` (ideal, frictionless cylinders, virtual work); the
forces follow by solving that 3x3 system. A cylinder pushing with ``F > 0`` acts on its ``to`` body with
``F (P_to - P_from) / c`` at ``P_to`` and on its ``from`` body with the opposite force at ``P_from``.

Pins. The pin of joint ``i`` carries the transmitted wrench minus every cylinder force that crosses the cut
at joint ``i`` (one end in the child subtree, the other not), taken on its subtree end: pin A = f(boom_joint)
- boom cylinder on the boom; pin B = f(stick_joint) - stick cylinder on the stick - bucket cylinder on the
bucket (it runs boom -> bucket, so it crosses cut B); pin C = f(bucket_joint) - bucket cylinder on the
bucket. Pin wrenches are reported on the child body at its pin, in base_link axes
``[fx, fy, fz, mx, my, mz]`` (moment about the pin); a pin carries no moment about its axis. Seen from its
earlier body, a cylinder's force ``F_i`` acts on its moving end at ``P - O_j`` from pin j, and its moment
about that pin is ``-F_i dc_i/dq_j`` (virtual work); the crossing cylinders' moments thus sum to
``-(J_c^T F)_j = -tau_j``, which cancels the transmitted moment exactly: the vectorised backend reports the
hinge's ``my = 0`` rather than the round-off of that difference.

External loads: a tip force ``(..., 2)`` [Fx, Fz] on the bucket at ``bucket_tip`` and the material weight
``payload_mass * g`` at config ``bucket.payload_centroid_xz_m`` (bucket frame; its inertia is neglected).
For Pinocchio's RNEA they enter as ``fext`` (``pinocchio.StdVec_Force``, one force per joint in that joint's
local frame about its origin). Forward dynamics (``pinocchio.aba``) takes instead the generalised forces of
the cylinders and the loads by virtual work (``generalized_forces``: ``J_c^T F + J_tip^T F_tip + J_p^T W``),
evaluated over a batch at once or, in the force condition's time stepper, on plain floats.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio

from excavator_ros.model import cylinders, kinematics

PIN_NAMES: tuple[str, str, str] = ("A", "B", "C")
BACKENDS: tuple[str, str] = ("vectorized", "pinocchio")


@dataclass(frozen=True)
class NEResult:
    """Inverse dynamics of a batch: ``tau`` (N, 3) N m, ``cylinder_force`` (N, 3) N (positive pushing),
    ``pin_force`` {"A", "B", "C"} -> (N, 6) wrench on the child body at its pin, base_link axes."""

    tau: np.ndarray
    cylinder_force: np.ndarray
    pin_force: dict[str, np.ndarray]


# ---------------------------------------------------------------------------------------------- inputs
def _batch(*arrays) -> tuple[tuple[int, ...], tuple[np.ndarray, ...]]:
    """The common leading shape of (..., 3) arrays and the arrays as one (N, 3) batch."""
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    return shape[:-1], tuple(np.broadcast_to(a, shape).reshape(-1, 3) for a in arrays)


def _loads(n: int, tip_force, payload_mass) -> tuple[np.ndarray, np.ndarray]:
    """Tip force (n, 2) and payload mass (n,), zero when None."""
    force = np.zeros((n, 2)) if tip_force is None else np.broadcast_to(np.asarray(tip_force, float), (n, 2))
    mass = np.zeros(n) if payload_mass is None else np.broadcast_to(np.asarray(payload_mass, float), (n,))
    return force, mass


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: unknown: choose one of {', '.join(BACKENDS)}")


def _planar_wrench(force_xz: np.ndarray, lever_xz: np.ndarray) -> np.ndarray:
    """(..., 6) base_link wrench of a planar force ``[Fx, Fz]`` acting at ``lever_xz`` from the moment point."""
    fx, fz = force_xz[..., 0], force_xz[..., 1]
    my = lever_xz[..., 1] * fx - lever_xz[..., 0] * fz
    zero = np.zeros_like(fx)
    return np.stack((fx, zero, fz, zero, my, zero), axis=-1)


# ----------------------------------------------------------------------------------------- cylinders
def _cylinder_map(arm, q) -> cylinders.CylinderMap:
    return cylinders.CylinderMap(arm, kinematics.Chain(arm, np.asarray(q, dtype=float)))


def _columns(a) -> list:
    return [a[..., k] for k in range(a.shape[-1])]


def cylinder_forces_on(cylinder_map: cylinders.CylinderMap, tau, out: np.ndarray | None = None) -> list:
    """Cylinder force columns ``F`` with ``J_c^T F = tau`` (3 columns ``tau``) on a CylinderMap (J_c is lower
    triangular: cylinder i drives joint i and none after it, so ``F`` follows by back substitution);
    ``out``: an array ``shape + (3,)`` to write them into."""
    return kinematics.solve_lower_triangular(cylinder_map.jacobian_rows(), tau, transposed=True, out=out)


def cylinder_forces(arm, q, tau) -> np.ndarray:
    """Cylinder forces ``F`` (..., 3) with ``J_c(q)^T F = tau`` (ideal cylinders)."""
    tau = np.asarray(tau, dtype=float)
    cylinder_map = _cylinder_map(arm, q)
    shape = np.broadcast_shapes(cylinder_map.chain.shape, tau.shape[:-1])
    return kinematics.stack_columns(cylinder_forces_on(cylinder_map, _columns(tau)), shape)


def joint_torques(arm, q, cylinder_force) -> np.ndarray:
    """Generalised torques ``tau = J_c(q)^T F`` (..., 3) of the cylinder forces."""
    force = np.asarray(cylinder_force, dtype=float)
    cylinder_map = _cylinder_map(arm, q)
    shape = np.broadcast_shapes(cylinder_map.chain.shape, force.shape[:-1])
    tau = kinematics.matrix_vector(kinematics.transpose(cylinder_map.jacobian_rows()), _columns(force))
    return kinematics.stack_columns(tau, shape)


def _crossing_columns(arm, cylinder_map: cylinders.CylinderMap, force) -> list:
    """Per joint, [fx, fz, my] columns of the wrench on the joint's child subtree from the cylinders crossing
    its cut (base_link axes, moment about the joint's pin); ``force``: 3 cylinder force columns.

    The cylinders crossing cut j are those whose row of J_c has a (structurally) non-zero entry j: joint j
    turns one end (the moving end, on the subtree side) and not the other. Its force on that end is
    ``F c^-1 D`` (D from the fixed to the moving end) and its moment about pin j ``-F dc/dq_j``."""
    rows = cylinder_map.jacobian_rows()
    out = [[kinematics.ZERO] * 3 for _ in range(3)]
    for i, ((fx, fz), push) in enumerate(zip(_moving_end_forces(cylinder_map, force), force)):
        for joint in range(3):
            if rows[i][joint] is kinematics.ZERO:
                continue
            wrench = out[joint]
            wrench[0], wrench[1] = wrench[0] + fx, wrench[1] + fz
            wrench[2] = wrench[2] - push * rows[i][joint]
    return out


def _moving_end_forces(cylinder_map: cylinders.CylinderMap, force) -> list:
    """Per cylinder, the (x, z) columns of its force on its moving end: ``F / c`` times D (cylinders)."""
    out = []
    for i, (push, inverse) in enumerate(zip(force, cylinder_map.inverse_length)):
        _, (dx, dz) = cylinder_map.moving_end(i)
        along = push * inverse
        out.append((along * dx, along * dz))
    return out


def _pin_wrenches(cylinder_map: cylinders.CylinderMap, force, transmitted, shape) -> dict[str, np.ndarray]:
    """Pin wrenches (..., 6) from the transmitted subtree forces (per joint, [fx, fz] columns) minus the
    forces of the cylinders crossing each cut, written once into each array; my = 0 (module docstring)."""
    rows = cylinder_map.jacobian_rows()
    moving = _moving_end_forces(cylinder_map, force)
    pins = {}
    for joint, (name, (fx, fz)) in enumerate(zip(PIN_NAMES, transmitted)):
        crossing_x, crossing_z = kinematics.ZERO, kinematics.ZERO
        for i, (cx, cz) in enumerate(moving):
            if rows[i][joint] is not kinematics.ZERO:
                crossing_x, crossing_z = crossing_x + cx, crossing_z + cz
        pin = np.zeros(tuple(shape) + (6,))
        for k, column, crossing in ((0, fx, crossing_x), (2, fz, crossing_z)):
            if crossing is kinematics.ZERO:
                pin[..., k] = column
            else:
                np.subtract(column, crossing, out=pin[..., k])
        pins[name] = pin
    return pins


def _wrench_array(columns, shape) -> np.ndarray:
    """[fx, fz, my] columns -> (..., 6) wrench [fx, 0, fz, 0, my, 0]."""
    out = np.zeros(tuple(shape) + (6,))
    for k, column in zip((0, 2, 4), columns):
        out[..., k] = 0.0 if column is kinematics.ZERO else column
    return out


def _subtract_planar(wrench: np.ndarray, columns) -> np.ndarray:
    """``wrench`` (..., 6) minus the planar wrench of the [fx, fz, my] ``columns``, in place (the planar
    components alone: what :func:`_wrench_array` of the columns would subtract)."""
    for k, column in zip((0, 2, 4), columns):
        if column is not kinematics.ZERO:
            wrench[..., k] -= column
    return wrench


def crossing_cylinder_wrenches(arm, q, cylinder_force) -> np.ndarray:
    """Wrench (N, 3, 6) on the child subtree of each joint from the cylinders crossing that joint's cut,
    base_link axes, moment about the joint's pin."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    force = np.asarray(cylinder_force, dtype=float).reshape(-1, 3)
    columns = _crossing_columns(arm, _cylinder_map(arm, q), _columns(force))
    return np.stack([_wrench_array(c, (q.shape[0],)) for c in columns], axis=1)


def generalized_forces(arm, cylinder_map: cylinders.CylinderMap, cylinder_force, tip_force, payload_mass) -> list:
    """Generalised forces (3 columns) of the cylinder forces, the tip force (Fx, Fz) and the payload weight,
    by virtual work: ``J_c^T F + J_tip^T F_tip + J_payload^T [0, -m_p g]`` (columns or plain floats); a force
    F at a bucket point P gives (P - O_j) x F about every pin O_j."""
    chain = cylinder_map.chain
    rows = cylinder_map.jacobian_rows()
    tip_x, tip_z = chain.point(3, kinematics.tip_local(arm))
    centroid_x, _ = chain.point(3, arm.cfg.bucket.payload_centroid_xz_m)
    fx, fz = tip_force
    weight = -arm.cfg.gravity_m_s2 * payload_mass
    tau = []
    for j in range(3):
        ox, oz = chain.origin[j + 1]
        tau.append((tip_x - ox) * fz - (tip_z - oz) * fx + (centroid_x - ox) * weight + rows[0][j] * cylinder_force[0]
                   + rows[1][j] * cylinder_force[1] + rows[2][j] * cylinder_force[2])
    return tau


# ------------------------------------------------------------------------------------ external loads
def _xyz(xz) -> np.ndarray:
    """A planar point or force [x, z] as a base_link / body 3-vector [x, 0, z]."""
    return np.array([xz[0], 0.0, xz[1]], dtype=float)


def _point_loads(arm, tip_force, payload_mass: float) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(body 3, point in the bucket frame, force in base_link axes) of the tip force and the payload weight."""
    return [(3, arm.model.frames[arm.tip_frame_id].placement.translation, _xyz(tip_force)),
            (3, _xyz(arm.cfg.bucket.payload_centroid_xz_m), _xyz((0.0, -payload_mass * arm.cfg.gravity_m_s2)))]


def external_forces(arm, tip_force=None, payload_mass: float = 0.0) -> pinocchio.StdVec_Force:
    """Pinocchio ``fext`` for one sample (tip force and payload weight on the bucket), each joint's entry in
    its local frame about its origin. Uses ``arm.data.oMi``: call ``pinocchio.forwardKinematics`` at ``q``
    first."""
    fext = pinocchio.StdVec_Force()
    for _ in range(arm.model.njoints):
        fext.append(pinocchio.Force.Zero())
    loads = _point_loads(arm, np.zeros(2) if tip_force is None else tip_force, payload_mass)
    for body in (1, 2, 3):
        on_body = [(point, force) for b, point, force in loads if b == body]
        if not on_body:
            continue
        joint = arm.joint_ids[body - 1]
        points = np.array([point for point, _ in on_body])
        local = np.array([force for _, force in on_body]) @ arm.data.oMi[joint].rotation   # R^T f, row-wise
        moments = points[:, [1, 2, 0]] * local[:, [2, 0, 1]] - points[:, [2, 0, 1]] * local[:, [1, 2, 0]]
        fext[joint] = pinocchio.Force(local.sum(axis=0), moments.sum(axis=0))
    return fext


# --------------------------------------------------------------------------------- inverse dynamics
def _inverse_pinocchio(arm, chain, tip_force, payload_mass) -> tuple[np.ndarray, list]:
    """Torques (N, 3) and transmitted wrenches (3 pins, each (N, 6), base_link axes, about each pin) by RNEA."""
    q, qd, qdd = chain.motion_arrays()
    model, data = arm.model, arm.data
    n = q.shape[0]
    tau = np.empty((n, 3))
    transmitted = np.empty((n, 3, 6))
    for k in range(n):
        pinocchio.forwardKinematics(model, data, q[k])
        fext = external_forces(arm, tip_force[k], float(payload_mass[k]))
        tau[k] = pinocchio.rnea(model, data, q[k], qd[k], qdd[k], fext)
        for j, jid in enumerate(arm.joint_ids):
            rotation = data.oMi[jid].rotation
            transmitted[k, j, :3] = rotation @ data.f[jid].linear
            transmitted[k, j, 3:] = rotation @ data.f[jid].angular
    return tau, [transmitted[:, j].copy() for j in range(3)]


def _inverse_vectorized(arm, chain, tip_force, payload_mass) -> tuple[np.ndarray, list]:
    """Torques (N, 3) and the transmitted forces (per pin, [fx, fz] columns, base_link axes) by the planar
    Newton-Euler equations on the Chain, the whole batch at once (module docstring); the transmitted moment
    about each pin is the torque."""
    g = arm.cfg.gravity_m_s2
    fx, fz = np.ascontiguousarray(tip_force[:, 0]), np.ascontiguousarray(tip_force[:, 1])
    weight = -g * payload_mass                                         # payload weight, along z
    tip_x, tip_z = chain.lever(3, kinematics.tip_local(arm))
    centroid_x, centroid_z = arm.cfg.bucket.payload_centroid_xz_m
    payload_x = chain.cos[3] * centroid_x - chain.sin[3] * centroid_z   # x of its lever (the weight is along z)
    force_x, force_z = -fx, -fz - weight                               # what the loads take off the bucket
    moment = tip_z * fx - tip_x * fz - payload_x * weight              # ... and their moment about pin C
    tau, transmitted = np.empty(chain.shape + (3,)), [None] * 3
    for body in (3, 2, 1):
        if body < 3:                                                   # the child subtree, moved to this pin
            segment_x, segment_z = chain.segment[body]                 # child's pin - this pin
            moment = moment + segment_x * force_z - segment_z * force_x
        lever = chain.lever(body, arm.coms[body - 1], cache=False)
        ax, az = chain.point_acceleration(body, None, lever)           # centre of mass (eqs. 1, 17)
        mass = arm.masses[body - 1]
        inertial_x, inertial_z = mass * ax, mass * (az + g)             # m (a - g), eq. (2)
        force_x, force_z = force_x + inertial_x, force_z + inertial_z  # eq. (3): subtree balance
        moment = np.subtract(moment + arm.inertias_yy[body - 1] * chain.accel[body] + lever[0] * inertial_z,
                             lever[1] * inertial_x, out=tau[..., body - 1])          # the joint torque
        transmitted[body - 1] = (force_x, force_z)
    return tau, transmitted


def inverse_dynamics_on(arm, cylinder_map: cylinders.CylinderMap, tip_force, payload_mass,
                        backend: str = "vectorized") -> NEResult:
    """:func:`inverse_dynamics` of an (N,) batch on a CylinderMap whose chain carries the motion
    (``Chain.set_motion(qd, qdd)``), with (N, 2) tip forces and (N,) payloads: nothing of q is recomputed
    (``conditions.mixed``)."""
    _check_backend(backend)
    chain = cylinder_map.chain
    solve = _inverse_vectorized if backend == "vectorized" else _inverse_pinocchio
    tau, transmitted = solve(arm, chain, tip_force, payload_mass)
    cylinder_force = np.empty(tau.shape)
    force = cylinder_forces_on(cylinder_map, _columns(tau), out=cylinder_force)
    if backend == "vectorized":
        pins = _pin_wrenches(cylinder_map, force, transmitted, chain.shape)
    else:
        crossing = _crossing_columns(arm, cylinder_map, force)
        pins = {name: _subtract_planar(transmitted[k], crossing[k]) for k, name in enumerate(PIN_NAMES)}
    return NEResult(tau=tau, cylinder_force=cylinder_force, pin_force=pins)


def inverse_dynamics(arm, q, qd, qdd, tip_force=None, payload_mass=None, backend: str = "vectorized"
                     ) -> NEResult:
    """Joint torques, cylinder forces and pin wrenches A, B, C for one sample (3,) or a batch (N, 3) (the
    results keep that leading shape). ``tip_force`` (..., 2) on the bucket tip, ``payload_mass`` (...)."""
    _check_backend(backend)
    shape, (q, qd, qdd) = _batch(q, qd, qdd)
    tip, payload = _loads(q.shape[0], np.reshape(tip_force, (-1, 2)) if tip_force is not None else None,
                          np.reshape(payload_mass, -1) if payload_mass is not None else None)
    chain = kinematics.Chain(arm, q).set_motion(qd, qdd)
    result = inverse_dynamics_on(arm, cylinders.CylinderMap(arm, chain), tip, payload, backend)
    return NEResult(tau=result.tau.reshape(shape + (3,)), cylinder_force=result.cylinder_force.reshape(shape + (3,)),
                    pin_force={name: pin.reshape(shape + (6,)) for name, pin in result.pin_force.items()})


# --------------------------------------------------------------------------------- forward dynamics
def forward_dynamics_sample(arm, cylinder_map: cylinders.CylinderMap, qd, cylinder_force, tip_force,
                            payload_mass: float) -> list:
    """Joint accelerations (3 floats) of one sample given as plain floats (the force condition's time
    stepper): ``pinocchio.aba`` under :func:`generalized_forces`. ``cylinder_map`` is on a scalar Chain at q
    (``kinematics.Chain(arm, q_floats)``); ``qd``, ``cylinder_force``, ``tip_force`` are float sequences."""
    tau = generalized_forces(arm, cylinder_map, cylinder_force, tip_force, payload_mass)
    q = cylinder_map.chain.theta
    return pinocchio.aba(arm.model, arm.data, np.array(q), np.array(qd), np.array(tau)).tolist()


def forward_dynamics(arm, q, qd, cylinder_force, tip_force=None, payload_mass=None, backend: str = "pinocchio"
                     ) -> np.ndarray:
    """Joint accelerations (..., 3) under cylinder forces ``F`` (``tau = J_c^T F``) and the loads.

    ``backend="pinocchio"`` (default) runs ``pinocchio.aba`` per sample under the generalised forces of the
    cylinders, the tip force and the payload weight (:func:`generalized_forces`, by virtual work, evaluated
    for the whole batch at once); ``"vectorized"`` solves Kane's ``M qdd = J_c^T F - h`` for the whole batch.
    """
    _check_backend(backend)
    shape, (q, qd, cylinder_force) = _batch(q, qd, cylinder_force)
    tip, payload = _loads(q.shape[0], np.reshape(tip_force, (-1, 2)) if tip_force is not None else None,
                          np.reshape(payload_mass, -1) if payload_mass is not None else None)
    if backend == "vectorized":
        from excavator_ros.model import kane   # sympy (~0.7 s to import): only for this backend

        tau = joint_torques(arm, q, cylinder_force)
        qdd = kane.forward_dynamics(kane.KaneParameters.from_arm(arm), q, qd, tau, tip, payload)
        return qdd.reshape(shape + (3,))
    tau = kinematics.stack_columns(generalized_forces(arm, _cylinder_map(arm, q), _columns(cylinder_force),
                                                      (tip[:, 0], tip[:, 1]), payload), q.shape[:1])
    model, data = arm.model, arm.data
    qdd = np.empty_like(q)
    for k in range(q.shape[0]):
        qdd[k] = pinocchio.aba(model, data, q[k], qd[k], tau[k])
    return qdd.reshape(shape + (3,))


def mechanical_energy(arm, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic and potential energy (N,) J of the arm (Pinocchio), potential from base_link z = 0."""
    _, (q, qd) = _batch(q, qd)
    kinetic = np.array([pinocchio.computeKineticEnergy(arm.model, arm.data, qk, vk) for qk, vk in zip(q, qd)])
    potential = np.array([pinocchio.computePotentialEnergy(arm.model, arm.data, qk) for qk in q])
    return kinetic, potential


# ---------------------------------------------------------------------------- pressures, power, energy
def chamber_pressures(arm, cylinder_force) -> np.ndarray:
    """Pressure (..., 3) Pa in the working chamber: head side ``F / A_head`` when pushing, annulus
    ``-F / A_rod`` when pulling; ``count`` identical cylinders share the force."""
    force = np.asarray(cylinder_force, dtype=float)
    specs = arm.cylinder_specs
    head = np.array([s.count * np.pi / 4.0 * s.bore_m ** 2 for s in specs])
    annulus = np.array([s.count * np.pi / 4.0 * (s.bore_m ** 2 - s.rod_m ** 2) for s in specs])
    area = np.where(force >= 0.0, head, -annulus)
    return np.divide(force, area, out=area)                      # -F / A_rod, the same rounding


def power(cylinder_force, cylinder_rate) -> np.ndarray:
    """Hydraulic power per cylinder ``|F c_dot|`` (..., 3) W, eq. (5)."""
    product = np.asarray(cylinder_force, dtype=float) * np.asarray(cylinder_rate, dtype=float)
    return np.abs(product, out=product)


def total_power(cylinder_power) -> np.ndarray:
    """Total power (...) W, eq. (6): the sum over the three cylinders (of energies too: total energy)."""
    cylinder_power = np.asarray(cylinder_power, dtype=float)
    return cylinder_power[..., 0] + cylinder_power[..., 1] + cylinder_power[..., 2]


def energy(t, power_series) -> np.ndarray:
    """Cumulative trapezoid ``int P dt`` along the time axis 0 (J), starting at 0, of a series (N,) or (N, k).

    The rule and the rounding of ``scipy.integrate.cumulative_trapezoid(..., axis=0, initial=0)``: strips
    ``dt (P_i + P_i+1) / 2`` summed in order (computed as ``(P_i + P_i+1) (dt / 2)``: halving is exact, so
    the same numbers); each column on its own (contiguous), which numpy sums several times faster than a
    running sum down axis 0 of the whole (N, k) array."""
    power_series = np.asarray(power_series, dtype=float)
    half_step = np.diff(np.asarray(t, dtype=float))
    half_step *= 0.5
    columns = power_series.reshape(power_series.shape[0], -1)
    out = np.empty_like(columns)
    out[:1] = 0.0
    strips = np.empty_like(half_step)
    for k in range(columns.shape[1]):                # the k columns (cylinders), not the samples
        column = columns[:, k]
        np.add(column[1:], column[:-1], out=strips)
        strips *= half_step
        np.cumsum(strips, out=strips)
        out[1:, k] = strips
    return out.reshape(power_series.shape)
