"""Hydraulic cylinders as kinematic constraints: eqs. (13)-(15) and (20)-(22) of the paper, corrected.

Each cylinder acts between a mount P_from on one body and a mount P_to on another (config ``cylinders``;
the boom cylinder base -> boom, eq. 13; the stick cylinder boom -> stick, eq. 14; the bucket cylinder
boom -> bucket, eq. 15). With d = P_to - P_from (both in base_link, from kinematics.point_position):

    c       = |d|                                              (eqs. 13-15; the printed ones carry sign
                                                                slips and eq. 15 lost its z component)
    dc/dq   = d . (dP_to/dq - dP_from/dq) / c                  (eqs. 20-22, which are garbled in print)
    cd      = J_c(q) qd
    cdd     = J_c(q) qdd + beta(q, qd),
    beta    = (|dd|^2 + d . dd_velocity_product) / c - (d . dd)^2 / c^3

where dd = d(d)/dt and dd_velocity_product is the part of d2(d)/dt2 that does not depend on qdd.

Cylinder i drives joint i: one end is on link i, the other on a body before it, so c_i depends on
theta_i given the earlier angles. The inverse map is therefore closed form and sequential (boom, stick,
bucket): in the triangle pivot O_i - other mount - mount on link i, the law of cosines gives the angle at
the pivot, and the branch is the one on which dc_i/dtheta_i has the sign it has in the middle of the
joint ranges (no dead centre is crossed inside the workspace, checked in the tests).

Single samples (q.shape == (3,)) or batches (..., 3); no Python loops over samples.
"""
from __future__ import annotations

from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np

from .arm import Arm
from .config import CylinderConfig
from .kinematics import (ReachError, check_finite, check_joint_limits, joint_origins, link_angles, point_acceleration,
                         point_jacobian, point_position, point_velocity, solve_batched, wrap_to_limits)


def _mounts(spec: CylinderConfig):
    return ((spec.from_.body, np.asarray(spec.from_.xz_m)), (spec.to.body, np.asarray(spec.to.xz_m)))


def mount_points(arm: Arm, q: np.ndarray) -> Dict[str, Tuple[np.ndarray, np.ndarray]]:
    """Cylinder name -> (P_from, P_to), each (..., 2) in base_link (for drawing and for checks)."""
    return {name: tuple(point_position(arm, q, body, xz) for body, xz in _mounts(spec))
            for name, spec in zip(arm.cylinder_names, arm.cylinder_specs)}


def _vectors(arm: Arm, q: np.ndarray, qd: Optional[np.ndarray] = None, qdd: Optional[np.ndarray] = None):
    """d = P_to - P_from (..., 3, 2) and, when asked, its time derivative and second derivative."""
    d, dd, ddd = [], [], []
    for spec in arm.cylinder_specs:
        (b_from, x_from), (b_to, x_to) = _mounts(spec)
        d.append(point_position(arm, q, b_to, x_to) - point_position(arm, q, b_from, x_from))
        if qd is not None:
            dd.append(point_velocity(arm, q, qd, b_to, x_to) - point_velocity(arm, q, qd, b_from, x_from))
        if qdd is not None:
            ddd.append(point_acceleration(arm, q, qd, qdd, b_to, x_to)
                       - point_acceleration(arm, q, qd, qdd, b_from, x_from))
    stack = (lambda parts: np.stack(parts, axis=-2) if parts else None)
    return stack(d), stack(dd), stack(ddd)


def lengths(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Pin-to-pin cylinder lengths c (..., 3), eqs. (13)-(15) corrected."""
    d, _, _ = _vectors(arm, q)
    return np.linalg.norm(d, axis=-1)


def jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """J_c = dc/dq (..., 3, 3), row i = cylinder i (eqs. 20-22 corrected; lower triangular here)."""
    rows = []
    for spec in arm.cylinder_specs:
        (b_from, x_from), (b_to, x_to) = _mounts(spec)
        d = point_position(arm, q, b_to, x_to) - point_position(arm, q, b_from, x_from)
        dd_dq = point_jacobian(arm, q, b_to, x_to) - point_jacobian(arm, q, b_from, x_from)
        rows.append(np.einsum("...k,...kj->...j", d, dd_dq) / np.linalg.norm(d, axis=-1)[..., None])
    return np.stack(rows, axis=-2)


def rates(arm: Arm, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Extension rates cd = J_c(q) qd (..., 3)."""
    d, dd, _ = _vectors(arm, q, qd)
    return (d * dd).sum(axis=-1) / np.linalg.norm(d, axis=-1)


def accelerations(arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Extension accelerations cdd = J_c qdd + beta(q, qd) (..., 3), second-order term included."""
    d, dd, ddd = _vectors(arm, q, qd, qdd)
    c = np.linalg.norm(d, axis=-1)
    d_dot_dd = (d * dd).sum(axis=-1)
    return ((dd * dd).sum(axis=-1) + (d * ddd).sum(axis=-1)) / c - d_dot_dd ** 2 / c ** 3


def bias(arm: Arm, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """beta(q, qd) = cdd at qdd = 0 (the velocity-product term), (..., 3)."""
    qd = np.asarray(qd, dtype=np.float64)
    return accelerations(arm, q, qd, np.zeros_like(qd))


def stroke_limits(arm: Arm) -> Tuple[np.ndarray, np.ndarray]:
    """(min_length, max_length) of the three cylinders, each (3,)."""
    return (np.array([s.min_length_m for s in arm.cylinder_specs]),
            np.array([s.max_length_m for s in arm.cylinder_specs]))


def stroke_fraction(arm: Arm, c: np.ndarray) -> np.ndarray:
    """Position in the stroke, 0 = fully retracted, 1 = fully extended (..., 3)."""
    low, high = stroke_limits(arm)
    return (np.asarray(c, dtype=np.float64) - low) / (high - low)


def _describe_lengths(c_flat: np.ndarray, names) -> Callable[[int], str]:
    return lambda i: "point {} ({})".format(
        i, ", ".join(f"{n}={v:.6g} m" for n, v in zip(names, c_flat[i])))


def stroke_check(arm: Arm, c: np.ndarray) -> None:
    """ReachError (reason "stroke", name = the cylinder) for the first sample outside a stroke range."""
    low, high = stroke_limits(arm)
    flat = np.asarray(c, dtype=np.float64).reshape(-1, 3)
    bad = (flat < low) | (flat > high)
    if not bad.any():
        return
    index = int(np.flatnonzero(bad.any(axis=1))[0])
    i = int(np.flatnonzero(bad[index])[0])
    name, value = arm.cylinder_names[i], float(flat[index, i])
    raise ReachError(index, "stroke",
                     f"{_describe_lengths(flat, arm.cylinder_names)(index)}: {name} length {value:.6g} m "
                     f"outside its stroke [{low[i]:.6g}, {high[i]:.6g}] m", name, value)


def senses(arm: Arm) -> np.ndarray:
    """Sign of dc_i/dtheta_i in the middle of the joint ranges (selects the inverse branch), (3,)."""
    mid = 0.5 * (arm.joint_lower + arm.joint_upper)
    return np.sign(np.diagonal(jacobian(arm, mid)))


def _solve_joint(arm: Arm, i: int, q: np.ndarray, c_i: np.ndarray, sense: float) -> Tuple[np.ndarray, np.ndarray]:
    """theta_i from c_i given q[..., :i] (law of cosines at pivot O_i); also the cosine (|.| <= 1 valid)."""
    spec = arm.cylinder_specs[i]
    link = arm.link_names[i]
    (b_from, x_from), (b_to, x_to) = _mounts(spec)
    other_body, other_xz, local = (b_from, x_from, x_to) if b_to == link else (b_to, x_to, x_from)
    pivot = joint_origins(arm, q)[..., i, :]
    u = point_position(arm, q, other_body, other_xz) - pivot
    d = np.linalg.norm(u, axis=-1)
    r = float(np.hypot(*local))
    cosine = (r ** 2 + d ** 2 - c_i ** 2) / (2.0 * d * r)
    parent_angle = link_angles(q)[..., i - 1] if i else 0.0
    theta = (np.arctan2(u[..., 1], u[..., 0]) + sense * np.arccos(np.clip(cosine, -1.0, 1.0))
             - np.arctan2(local[1], local[0]) - parent_angle)
    return theta, cosine


def joints_from_lengths(arm: Arm, c: np.ndarray, cd: Optional[np.ndarray] = None,
                        cdd: Optional[np.ndarray] = None
                        ) -> Union[np.ndarray, Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]]:
    """Joint angles from cylinder lengths (closed form, boom -> stick -> bucket); with rates, also motion.

    Returns q (..., 3) when only ``c`` is given, else (q, qd, qdd) with qd = J_c^-1 cd and
    qdd = J_c^-1 (cdd - beta(q, qd)) (qdd is None without ``cdd``). ReachError for the first sample
    outside a stroke ("stroke"), that cannot be assembled ("no assembly") or outside the joint limits,
    or whose c, cd or cdd holds a NaN or inf ("not finite").
    """
    c = np.asarray(c, dtype=np.float64)
    describe = _describe_lengths(c.reshape(-1, 3), arm.cylinder_names)
    given_rates = {name: np.broadcast_to(np.asarray(v, dtype=np.float64), c.shape).reshape(-1, 3)
                   for name, v in (("cd", cd), ("cdd", cdd)) if v is not None}
    check_finite(describe, c=c.reshape(-1, 3), **given_rates)
    stroke_check(arm, c)
    sense = senses(arm)
    q = np.zeros(c.shape)
    for i in range(3):
        theta, cosine = _solve_joint(arm, i, q, c[..., i], sense[i])
        broken = np.abs(cosine).reshape(-1) > 1.0
        if broken.any():
            index = int(np.flatnonzero(broken)[0])
            name = arm.cylinder_names[i]
            raise ReachError(index, "no assembly", f"{describe(index)}: {name} cannot close its triangle "
                             f"with the pins at these lengths", name, float(c.reshape(-1, 3)[index, i]))
        q[..., i] = theta
    q = wrap_to_limits(arm, q)
    check_joint_limits(arm, q, describe)
    if cd is None:
        if cdd is not None:
            raise ValueError("joints_from_lengths: cdd given without cd")
        return q
    jac = jacobian(arm, q)
    qd = solve_batched(jac, np.broadcast_to(np.asarray(cd, dtype=np.float64), q.shape))
    qdd = None
    if cdd is not None:
        qdd = solve_batched(jac, np.broadcast_to(np.asarray(cdd, dtype=np.float64), q.shape) - bias(arm, q, qd))
    return q, qd, qdd


__all__ = ["mount_points", "lengths", "jacobian", "rates", "accelerations", "bias",
           "stroke_limits", "stroke_fraction", "stroke_check", "senses", "joints_from_lengths"]
