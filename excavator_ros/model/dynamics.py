"""Newton-Euler dynamics of the arm (paper eqs. 1-3), cylinder and pin forces, pressures, power (eqs. 5-6).

Two interchangeable backends compute the same quantities:

``backend="pinocchio"``
    Pinocchio's recursive Newton-Euler algorithm on the URDF, one sample at a time: the forward pass is
    eq. (1) (velocities and accelerations from boom to bucket, with the stick's own angular velocity in the
    last term, NOTES.md), eq. (2) gives each body's inertial wrench and the backward pass is the balance
    eq. (3). ``data.f[joint]`` is then the spatial force the parent transmits to the child *subtree* through
    the joint, in the joint's local frame about the joint origin; it includes the actuation.
``backend="vectorized"`` (default)
    The same quantities over a whole trajectory at once: joint torques and centre-of-mass accelerations from
    the lambdified Kane equations (``kane``), and the transmitted forces from the planar balance of eq. (3)
    summed from the bucket down: ``f_C = m3 (a3 - g) - F_tip - m_p g``, ``f_B = f_C + m2 (a2 - g)``,
    ``f_A = f_B + m1 (a1 - g)``, with the transmitted moment about each pin equal to its joint torque.

Cylinders. ``tau = J_c^T F`` with ``J_c = dc/dq`` (ideal, frictionless cylinders, virtual work); the
forces follow by solving that 3x3 system. A cylinder pushing with ``F > 0`` acts on its ``to`` body with
``F (P_to - P_from) / c`` at ``P_to`` and on its ``from`` body with the opposite force at ``P_from``.

Pins. The pin of joint ``i`` carries the transmitted wrench minus every cylinder force that crosses the cut
at joint ``i`` (one end in the child subtree, the other not), taken on its subtree end: pin A = f(boom_joint)
- boom cylinder on the boom; pin B = f(stick_joint) - stick cylinder on the stick - bucket cylinder on the
bucket (it runs boom -> bucket, so it crosses cut B); pin C = f(bucket_joint) - bucket cylinder on the
bucket. Pin wrenches are reported on the child body at its pin, in base_link axes
``[fx, fy, fz, mx, my, mz]`` (moment about the pin); a pin carries no moment about its axis.

External loads: a tip force ``(..., 2)`` [Fx, Fz] on the bucket at ``bucket_tip`` and the material weight
``payload_mass * g`` at config ``bucket.payload_centroid_xz_m`` (bucket frame; its inertia is neglected).
For Pinocchio they enter as ``fext`` (``pinocchio.StdVec_Force``, one force per joint in that joint's
local frame about its origin).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio
from scipy.integrate import cumulative_trapezoid

from excavator_ros.model import cylinders, kane, kinematics
from excavator_ros.model.config import BODY_NAMES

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
def cylinder_forces(arm, q, tau) -> np.ndarray:
    """Cylinder forces ``F`` (..., 3) with ``J_c(q)^T F = tau`` (ideal cylinders)."""
    jac_t = np.swapaxes(cylinders.jacobian(arm, q), -1, -2)
    return np.linalg.solve(jac_t, np.asarray(tau, dtype=float)[..., None])[..., 0]


def joint_torques(arm, q, cylinder_force) -> np.ndarray:
    """Generalised torques ``tau = J_c(q)^T F`` (..., 3) of the cylinder forces."""
    return np.einsum("...ij,...i->...j", cylinders.jacobian(arm, q), np.asarray(cylinder_force, dtype=float))


def crossing_cylinder_wrenches(arm, q, cylinder_force) -> np.ndarray:
    """Wrench (N, 3, 6) on the child subtree of each joint from the cylinders crossing that joint's cut,
    base_link axes, moment about the joint's pin."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    force = np.asarray(cylinder_force, dtype=float).reshape(-1, 3)
    pins = kinematics.joint_origins(arm, q)
    mounts = cylinders.mount_points(arm, q)
    out = np.zeros((q.shape[0], 3, 6))
    for k, (name, spec) in enumerate(zip(arm.cylinder_names, arm.cylinder_specs)):
        p_from, p_to = (np.asarray(p, dtype=float).reshape(-1, 2) for p in mounts[name])
        axis = p_to - p_from
        push = force[:, k, None] * axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        ends = ((BODY_NAMES.index(spec.from_.body), p_from, -push), (BODY_NAMES.index(spec.to.body), p_to, push))
        for joint in range(3):                       # subtree of joint j = bodies j+1.. (base = 0)
            inside = [(point, f) for body, point, f in ends if body > joint]
            if len(inside) == 1:
                point, f = inside[0]
                out[:, joint] += _planar_wrench(f, point - pins[:, joint])
    return out


# ------------------------------------------------------------------------------------ external loads
def _xyz(xz) -> np.ndarray:
    """A planar point or force [x, z] as a base_link / body 3-vector [x, 0, z]."""
    return np.array([xz[0], 0.0, xz[1]], dtype=float)


def _point_loads(arm, tip_force, payload_mass: float, cylinder_force) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(body 1..3, point in the body frame, force in base_link axes) of every external point force: tip
    force, payload weight and, when given, both ends of every cylinder (an end on the base acts on the
    ground and is left out). Uses ``arm.data.oMi``."""
    loads = [(3, arm.model.frames[arm.tip_frame_id].placement.translation, _xyz(tip_force)),
             (3, _xyz(arm.cfg.bucket.payload_centroid_xz_m), _xyz((0.0, -payload_mass * arm.cfg.gravity_m_s2)))]
    if cylinder_force is not None:
        for spec, push in zip(arm.cylinder_specs, cylinder_force):
            ends = [(BODY_NAMES.index(mount.body), _xyz(mount.xz_m)) for mount in (spec.from_, spec.to)]
            world = [point if body == 0 else arm.data.oMi[arm.joint_ids[body - 1]].act(point)
                     for body, point in ends]
            along = push * (world[1] - world[0]) / np.linalg.norm(world[1] - world[0])
            loads += [(body, point, force) for (body, point), force in zip(ends, (-along, along)) if body]
    return loads


def external_forces(arm, tip_force=None, payload_mass: float = 0.0, cylinder_force=None
                    ) -> pinocchio.StdVec_Force:
    """Pinocchio ``fext`` for one sample (see ``_point_loads``), each joint's entry in its local frame about
    its origin. Uses ``arm.data.oMi``: call ``pinocchio.forwardKinematics`` at ``q`` first."""
    fext = pinocchio.StdVec_Force()
    for _ in range(arm.model.njoints):
        fext.append(pinocchio.Force.Zero())
    loads = _point_loads(arm, np.zeros(2) if tip_force is None else tip_force, payload_mass, cylinder_force)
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
def _inverse_pinocchio(arm, q, qd, qdd, tip_force, payload_mass) -> tuple[np.ndarray, np.ndarray]:
    """Torques (N, 3) and transmitted wrenches (N, 3, 6) (base_link axes, about each pin) by RNEA."""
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
    return tau, transmitted


def _inverse_vectorized(arm, q, qd, qdd, tip_force, payload_mass) -> tuple[np.ndarray, np.ndarray]:
    """Torques (N, 3) and transmitted wrenches (N, 3, 6) from Kane's equations and the planar eq. (3)."""
    params = kane.KaneParameters.from_arm(arm)
    tau, com_acc = kane.inverse_dynamics_with_accelerations(params, q, qd, qdd, tip_force, payload_mass)
    gravity = np.array([0.0, -params.gravity])
    masses = np.asarray(params.masses)
    body_force = masses[:, None] * (com_acc - gravity)                      # m_k (a_k - g), (N, 3, 2)
    body_force[:, 2] -= tip_force + payload_mass[:, None] * gravity         # loads on the bucket
    subtree = np.cumsum(body_force[:, ::-1], axis=1)[:, ::-1]               # f_A, f_B, f_C
    transmitted = np.zeros(q.shape[:1] + (3, 6))
    transmitted[..., 0] = subtree[..., 0]
    transmitted[..., 2] = subtree[..., 1]
    transmitted[..., 4] = -tau                                              # joint axis is -y
    return tau, transmitted


def inverse_dynamics(arm, q, qd, qdd, tip_force=None, payload_mass=None, backend: str = "vectorized"
                     ) -> NEResult:
    """Joint torques, cylinder forces and pin wrenches A, B, C for one sample (3,) or a batch (N, 3) (the
    results keep that leading shape). ``tip_force`` (..., 2) on the bucket tip, ``payload_mass`` (...)."""
    _check_backend(backend)
    shape, (q, qd, qdd) = _batch(q, qd, qdd)
    tip, payload = _loads(q.shape[0], np.reshape(tip_force, (-1, 2)) if tip_force is not None else None,
                          np.reshape(payload_mass, -1) if payload_mass is not None else None)
    solve = _inverse_vectorized if backend == "vectorized" else _inverse_pinocchio
    tau, transmitted = solve(arm, q, qd, qdd, tip, payload)
    force = cylinder_forces(arm, q, tau)
    pins = transmitted - crossing_cylinder_wrenches(arm, q, force)
    return NEResult(tau=tau.reshape(shape + (3,)), cylinder_force=force.reshape(shape + (3,)),
                    pin_force={name: pins[:, k].reshape(shape + (6,)) for k, name in enumerate(PIN_NAMES)})


# --------------------------------------------------------------------------------- forward dynamics
def forward_dynamics(arm, q, qd, cylinder_force, tip_force=None, payload_mass=None, backend: str = "pinocchio"
                     ) -> np.ndarray:
    """Joint accelerations (..., 3) under cylinder forces ``F`` (``tau = J_c^T F``) and the loads.

    ``backend="pinocchio"`` (default, fastest for the single samples of a time-stepper) runs
    ``pinocchio.aba`` per sample with the cylinders' pairs of end forces in ``fext`` (whose generalised force
    is ``J_c^T F`` by virtual work, without evaluating ``J_c``); ``"vectorized"`` solves Kane's
    ``M qdd = J_c^T F - h`` for the whole batch.
    """
    _check_backend(backend)
    shape, (q, qd, cylinder_force) = _batch(q, qd, cylinder_force)
    tip, payload = _loads(q.shape[0], np.reshape(tip_force, (-1, 2)) if tip_force is not None else None,
                          np.reshape(payload_mass, -1) if payload_mass is not None else None)
    if backend == "vectorized":
        tau = joint_torques(arm, q, cylinder_force)
        qdd = kane.forward_dynamics(kane.KaneParameters.from_arm(arm), q, qd, tau, tip, payload)
        return qdd.reshape(shape + (3,))
    model, data = arm.model, arm.data
    qdd = np.empty_like(q)
    no_torque = np.zeros(3)
    for k in range(q.shape[0]):
        pinocchio.forwardKinematics(model, data, q[k])
        fext = external_forces(arm, tip[k], float(payload[k]), cylinder_force[k])
        qdd[k] = pinocchio.aba(model, data, q[k], qd[k], no_torque, fext)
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
    return np.where(force >= 0.0, force / head, -force / annulus)


def power(cylinder_force, cylinder_rate) -> np.ndarray:
    """Hydraulic power per cylinder ``|F c_dot|`` (..., 3) W, eq. (5)."""
    return np.abs(np.asarray(cylinder_force, dtype=float) * np.asarray(cylinder_rate, dtype=float))


def total_power(cylinder_power) -> np.ndarray:
    """Total power (...) W, eq. (6): the sum over the three cylinders."""
    return np.sum(cylinder_power, axis=-1)


def energy(t, power_series) -> np.ndarray:
    """Cumulative trapezoid ``int P dt`` along the time axis 0 (J), starting at 0."""
    return cumulative_trapezoid(np.asarray(power_series, dtype=float), np.asarray(t, dtype=float), axis=0,
                                initial=0.0)
