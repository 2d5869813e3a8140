"""Kane's method for the boom-stick-bucket arm (paper eqs. 18-19) and the static model (eqs. 23-25).

The planar arm is derived once per process with ``sympy.physics.mechanics.KanesMethod``:

* generalised coordinates ``q = [theta1, theta2, theta3]`` and generalised speeds ``u_r = qdot_r``
  (the paper's choice, section 2.2), so the kinematic differential equations are ``qdot - u = 0``;
* the partial velocities of every point (eq. 19) and partial angular velocities follow from the frames
  ``A-X2Y2Z2`` (boom), ``B-X3Y3Z3`` (stick), ``C-X4Y4Z4`` (bucket) of eqs. (7)-(12) (corrected: eq. 10/11's
  ``l2 sin theta1`` is ``l1 sin theta1``);
* Kane's equations (eq. 18) ``F_r + F_r* = 0`` with ``F_r*`` from ``-m_i a_i`` and ``-I_i alpha_i`` and
  ``F_r`` from gravity, the tip force and the payload weight. A joint torque ``tau_r`` acting between
  body ``r-1`` and body ``r`` contributes exactly ``tau_r`` to ``F_r`` (its partial angular velocities
  are 1 on body ``r`` and cancel on the parent for ``u_r``), so the inverse dynamics is
  ``tau = -(F_r + F_r*)`` evaluated without actuators.

The symbolic result is lambdified to numpy with every physical number as an *argument* (lengths, masses,
inertias, centres of mass, gravity, payload centroid), so whole trajectories evaluate at once and sweeps
over masses never re-derive. The paper's planar ``(x, y)`` is base_link ``(x, z)``; the joints turn about
base_link ``-y``, i.e. counter-clockwise in the paper's plane, exactly as sympy's ``N.z`` rotations.

Static model, eqs. (23)-(25) with the corrections of NOTES.md and our sign check:

    T1 dc1/dth1                 + F.ds/dth1 - g [M1 dY1/dth1 + M2 dY2/dth1 + (M3 dY3/dth1 + Mp dYp/dth1)] = 0
    T2 dc2/dth2 + T3 dc3/dth2   + F.ds/dth2 - g [M2 dY2/dth2 + (M3 dY3/dth2 + Mp dYp/dth2)]              = 0
    T3 dc3/dth3                 + F.ds/dth3 - g [M3 dY3/dth3 + Mp dYp/dth3]                             = 0

with ``dY3/dth1 = l1 cos th1 + l2 cos th12 + x3 cos th123 - y3 sin th123`` (printed: ``l1 cos th12`` and
``y23``), ``dY2/dth2 = x2 cos th12 - y2 sin th12`` and so on. Gravity acts along ``-Y``, so its generalised
force is ``-M g dY/dth``; the printed ``+M g (...)`` is the sign of the weight's moment arm, not of the
generalised force. See docs/model_notes/dynamics.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from excavator_ros.model import dynamics, kinematics
from excavator_ros.model.config import LINK_NAMES


@dataclass(frozen=True)
class KaneParameters:
    """Every number the lambdified equations take, in the paper's planar body frames (x along the pin line).

    ``com_xz`` are the centres of mass in each body frame (row per body), ``inertia_yy`` the moments of
    inertia about the centre of mass and the joint axis (Table 1), ``payload_centroid_xz`` the point of the
    bucket frame where the material weight acts.
    """

    lengths: tuple[float, float, float]
    masses: tuple[float, float, float]
    inertia_yy: tuple[float, float, float]
    com_xz: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    gravity: float
    payload_centroid_xz: tuple[float, float]

    @classmethod
    def from_arm(cls, arm, payload_centroid_xz=None) -> "KaneParameters":
        """Rigid-body numbers as the arm read them back from its Pinocchio model (``Arm.from_urdf`` is
        honoured); gravity and the payload centroid from the configuration."""
        centroid = arm.cfg.bucket.payload_centroid_xz_m if payload_centroid_xz is None else payload_centroid_xz
        return cls(
            lengths=tuple(float(v) for v in arm.lengths),
            masses=tuple(float(v) for v in arm.masses),
            inertia_yy=tuple(float(v) for v in arm.inertias_yy),
            com_xz=tuple((float(x), float(z)) for x, z in arm.coms),
            gravity=float(arm.cfg.gravity_m_s2),
            payload_centroid_xz=(float(centroid[0]), float(centroid[1])),
        )

    def as_args(self) -> tuple[float, ...]:
        """Flat argument tuple in the order of ``_Derivation.parameter_symbols``."""
        coms = [v for xz in self.com_xz for v in xz]
        return (*self.lengths, *self.masses, *self.inertia_yy, *coms, self.gravity, *self.payload_centroid_xz)


@dataclass(frozen=True)
class _Derivation:
    """The cached symbolic derivation and its lambdified numpy functions."""

    q: tuple[sp.Symbol, ...]
    u: tuple[sp.Symbol, ...]
    ud: tuple[sp.Symbol, ...]
    load_symbols: tuple[sp.Symbol, ...]        # tip force Fx, Fz (base_link), payload mass
    parameter_symbols: tuple[sp.Symbol, ...]
    mass_matrix: sp.Matrix                     # M(q), from Kane's F_r*
    tau: sp.Matrix                             # -(F_r + F_r*) without actuators
    com_acceleration: sp.Matrix                # (6,) [ax, az] of the boom, stick, bucket centres of mass
    tau_and_accelerations: Callable            # (q, u, ud, loads, params) -> 9 arrays
    mass_matrix_fn: Callable                   # (q, params) -> 9 arrays (row-major)


def _chain(q, u, l1, l2, l3, coms, xp, yp):
    """Frames A-X2Y2Z2, B-X3Y3Z3, C-X4Y4Z4 (eqs. 7-9) turning with ``u`` and the points whose partial
    velocities (eq. 19) Kane's method needs: ground frame, link frames, centres of mass, tip, payload."""
    ground = me.ReferenceFrame("N")
    boom = ground.orientnew("B1", "Axis", (q[0], ground.z))
    stick = boom.orientnew("B2", "Axis", (q[1], boom.z))
    bucket = stick.orientnew("B3", "Axis", (q[2], stick.z))
    frames = (boom, stick, bucket)
    for frame, parent, ui in zip(frames, (ground, boom, stick), u):
        frame.set_ang_vel(parent, ui * parent.z)

    pin_a = me.Point("A")
    pin_a.set_vel(ground, 0)
    pin_b = pin_a.locatenew("B", l1 * boom.x)
    pin_c = pin_b.locatenew("C", l2 * stick.x)
    tip = pin_c.locatenew("tip", l3 * bucket.x)
    payload = pin_c.locatenew("payload", xp * bucket.x + yp * bucket.y)
    pins = (pin_a, pin_b, pin_c)
    centres = [pin.locatenew(f"G{i + 1}", cx * frame.x + cy * frame.y)
               for i, (pin, frame, (cx, cy)) in enumerate(zip(pins, frames, coms))]
    pin_b.v2pt_theory(pin_a, ground, boom)
    pin_c.v2pt_theory(pin_b, ground, stick)
    tip.v2pt_theory(pin_c, ground, bucket)
    payload.v2pt_theory(pin_c, ground, bucket)
    for centre, pin, frame in zip(centres, pins, frames):
        centre.v2pt_theory(pin, ground, frame)
    return ground, frames, centres, tip, payload


def _derive() -> _Derivation:
    """Kane's equations of the arm (eq. 18) and their lambdified numpy form; called once via ``derivation``."""
    q = me.dynamicsymbols("theta1:4")
    u = me.dynamicsymbols("u1:4")
    l1, l2, l3 = sp.symbols("l1:4", positive=True)
    masses = sp.symbols("m1:4", positive=True)
    inertias = sp.symbols("I1:4", positive=True)
    coms = [sp.symbols(f"x{i} y{i}", real=True) for i in (1, 2, 3)]
    g = sp.symbols("g", positive=True)
    xp, yp = sp.symbols("xp yp", real=True)
    fx, fz, mp = sp.symbols("F_x F_z m_p", real=True)
    ground, frames, centres, tip, payload = _chain(q, u, l1, l2, l3, coms, xp, yp)

    bodies = [me.RigidBody(name, centre, frame, mass, (me.outer(frame.z, frame.z) * inertia, centre))
              for name, centre, frame, mass, inertia in zip(LINK_NAMES, centres, frames, masses, inertias)]
    loads = [(centre, -mass * g * ground.y) for centre, mass in zip(centres, masses)]
    loads += [(tip, fx * ground.x + fz * ground.y), (payload, -mp * g * ground.y)]

    kane = me.KanesMethod(ground, q_ind=q, u_ind=u, kd_eqs=[qi.diff() - ui for qi, ui in zip(q, u)])
    fr, frstar = kane.kanes_equations(bodies, loads)

    q_s = sp.symbols("q1:4")
    u_s = sp.symbols("qd1:4")
    ud_s = sp.symbols("qdd1:4")
    symbol_of = {**{ui.diff(): udi for ui, udi in zip(u, ud_s)}, **dict(zip(u, u_s)), **dict(zip(q, q_s))}
    kinematic = {qi.diff(): ui for qi, ui in zip(q, u)}

    def plain_expr(expr):
        return sp.sympify(expr).subs(kinematic).xreplace(symbol_of)

    tau = (-(fr + frstar)).applyfunc(plain_expr)
    mass_matrix = kane.mass_matrix.applyfunc(plain_expr)
    com_acc = sp.Matrix([plain_expr(c.acc(ground).dot(axis)) for c in centres for axis in (ground.x, ground.y)])

    parameter_symbols = (l1, l2, l3, *masses, *inertias, *[s for xy in coms for s in xy], g, xp, yp)
    load_symbols = (fx, fz, mp)
    args_dyn = (q_s, u_s, ud_s, load_symbols, parameter_symbols)
    tau_and_acc = sp.lambdify(args_dyn, [*tau, *com_acc], modules="numpy", cse=True)
    mass_fn = sp.lambdify((q_s, parameter_symbols), list(mass_matrix), modules="numpy", cse=True)
    return _Derivation(q=tuple(q_s), u=tuple(u_s), ud=tuple(ud_s), load_symbols=load_symbols,
                       parameter_symbols=parameter_symbols, mass_matrix=mass_matrix, tau=tau,
                       com_acceleration=com_acc, tau_and_accelerations=tau_and_acc, mass_matrix_fn=mass_fn)


@lru_cache(maxsize=1)
def derivation() -> _Derivation:
    """The symbolic derivation, done once per process (about half a second of sympy)."""
    return _derive()


def _stack(values: list, shape: tuple[int, ...], tail: tuple[int, ...]) -> np.ndarray:
    """Stack lambdified outputs (scalars or arrays) into an array of shape ``shape + tail``."""
    out = np.empty(shape + (len(values),))
    for k, value in enumerate(values):
        out[..., k] = value
    return out.reshape(shape + tail)


def _loads(shape: tuple[int, ...], tip_force, payload_mass) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tip force ``(..., 2)`` [Fx, Fz] and payload mass ``(...)`` broadcast to ``shape`` (zero when None)."""
    force = np.zeros(shape + (2,)) if tip_force is None else np.broadcast_to(tip_force, shape + (2,))
    mass = np.zeros(shape) if payload_mass is None else np.broadcast_to(payload_mass, shape)
    return force[..., 0], force[..., 1], mass


def inverse_dynamics_with_accelerations(params: KaneParameters, q, qd, qdd, tip_force=None,
                                        payload_mass=None) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques ``tau`` ``(..., 3)`` (eq. 18, ``tau = -(F_r + F_r*)``) and the centre-of-mass
    accelerations ``(..., 3, 2)`` [ax, az] of boom, stick, bucket, for a single sample or a batch.

    ``tip_force`` ``(..., 2)`` acts on the bucket at its tip, base_link [x, z]; ``payload_mass`` ``(...)``
    is a weight at the payload centroid (its inertia is not modelled).
    """
    q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
    shape = np.broadcast_shapes(q.shape, qd.shape, qdd.shape)[:-1]
    values = derivation().tau_and_accelerations(
        np.moveaxis(q, -1, 0), np.moveaxis(qd, -1, 0), np.moveaxis(qdd, -1, 0),
        _loads(shape, tip_force, payload_mass), params.as_args())
    tau = _stack(values[:3], shape, (3,))
    com_acc = _stack(values[3:], shape, (3, 2))
    return tau, com_acc


def inverse_dynamics(params: KaneParameters, q, qd, qdd, tip_force=None, payload_mass=None) -> np.ndarray:
    """Joint torques ``(..., 3)`` from Kane's equations (see ``inverse_dynamics_with_accelerations``)."""
    return inverse_dynamics_with_accelerations(params, q, qd, qdd, tip_force, payload_mass)[0]


def mass_matrix(params: KaneParameters, q) -> np.ndarray:
    """Kane's mass matrix ``M(q)`` ``(..., 3, 3)`` (the coefficient of ``u_dot`` in ``-F_r*``)."""
    q = np.asarray(q, dtype=float)
    return _stack(derivation().mass_matrix_fn(np.moveaxis(q, -1, 0), params.as_args()), q.shape[:-1], (3, 3))


def forward_dynamics(params: KaneParameters, q, qd, tau, tip_force=None, payload_mass=None) -> np.ndarray:
    """Joint accelerations ``M^-1 (tau - h(q, qd))`` with ``h`` the torques at zero acceleration."""
    q, qd, tau = (np.asarray(a, dtype=float) for a in (q, qd, tau))
    bias = inverse_dynamics(params, q, qd, np.zeros_like(q), tip_force, payload_mass)
    return np.linalg.solve(mass_matrix(params, q), (tau - bias)[..., None])[..., 0]


def _weight_arms(params: KaneParameters, q, body: int, local_xz) -> np.ndarray:
    """Horizontal lever arm (..., 3) of a point of body ``body`` (0 boom, 1 stick, 2 bucket) about the pins
    A, B, C: the factor of ``M g`` in eqs. (23)-(25), i.e. ``dY/dtheta_r``. For the bucket centre of mass
    about A it is ``l1 cos th1 + l2 cos th12 + x3 cos th123 - y3 sin th123`` (printed: ``l1 cos th12``,
    ``y23``); beyond the body's own joint it is 0."""
    angles = np.cumsum(np.asarray(q, dtype=float), axis=-1)
    x, y = local_xz
    segments = [params.lengths[m] * np.cos(angles[..., m]) for m in range(body)]
    segments.append(x * np.cos(angles[..., body]) - y * np.sin(angles[..., body]))
    arms = np.cumsum(np.stack(segments[::-1], axis=-1), axis=-1)[..., ::-1]      # sum over m >= r
    return np.concatenate((arms, np.zeros(arms.shape[:-1] + (2 - body,))), axis=-1)


def static_cylinder_forces(arm, q, tip_force=None, payload_mass=None, params: KaneParameters | None = None
                           ) -> np.ndarray:
    """Cylinder forces ``[T1, T2, T3]`` ``(..., 3)`` that hold the arm still at ``q`` (eqs. 23-25, corrected).

    ``tip_force`` ``(..., 2)`` [Fx, Fz] acts at the bucket tip (the paper's ``F . ds/dtheta`` with ``s`` the
    tip position), ``payload_mass`` ``(...)`` is the material weight at the payload centroid. The system is
    triangular (``c1`` depends on ``th1`` only, ``c2`` on ``th2``, ``c3`` on ``th2`` and ``th3``): eq. (25)
    gives ``T3``, eq. (24) then ``T2`` and eq. (23) ``T1`` (solved here as ``J_c^T T = tau_static``, the same
    triangular system, which stays valid for other mount choices).
    """
    return dynamics.cylinder_forces(arm, q, static_torques(arm, q, tip_force, payload_mass, params))


def static_torques(arm, q, tip_force=None, payload_mass=None, params: KaneParameters | None = None) -> np.ndarray:
    """The driving torques ``tau_r`` (..., 3) of eqs. (23)-(25): what the cylinders must supply,
    ``g sum_i M_i dY_i/dtheta_r - F . ds/dtheta_r``."""
    params = KaneParameters.from_arm(arm) if params is None else params
    q = np.asarray(q, dtype=float)
    fx, fz, payload = _loads(q.shape[:-1], tip_force, payload_mass)
    weights = sum(mass * _weight_arms(params, q, k, xz) for k, (mass, xz) in enumerate(zip(params.masses,
                                                                                          params.com_xz)))
    weights = weights + payload[..., None] * _weight_arms(params, q, 2, params.payload_centroid_xz)
    tip_jacobian = kinematics.tip_jacobian(arm, q)
    tip_work = fx[..., None] * tip_jacobian[..., 0, :] + fz[..., None] * tip_jacobian[..., 1, :]
    return params.gravity * weights - tip_work
