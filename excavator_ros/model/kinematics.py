"""Planar kinematics of the boom-stick-bucket chain: eqs. (7)-(12) and (16)-(19) of the paper, corrected.

Frames (docs/model_notes/kinematics.md): the paper's planar (x, y) is our (x, z) in base_link; every joint
turns about base_link -y, so positive angles turn x toward z (the paper's counter-clockwise sense).
q = [theta1, theta2, theta3] (boom from base_link x, stick relative to boom, bucket relative to stick);
the absolute link angles are phi_k = theta1 + ... + theta_k, and phi = phi_3 is the bucket angle (pitch).

With the boom foot A (the paper puts its origin there; ours is on the ground, so A is added) the corrected
eqs. (10)-(12) read:

    B   = A + l1 e(phi1)                                  (eq. 10 translation; printed "l2 sin" is l1)
    C   = B + l2 e(phi2)                                  (eq. 11 translation; printed l1/l2 swapped in y)
    P   = O_k + R(phi_k) p   for a point p of link k      (eq. 12; the tip is p = (l3, 0) of the bucket)

with e(a) = [cos a, sin a] and R(a) the planar rotation. Writing any point of link k as a sum of segment
vectors s_m (s_m = l_m e(phi_m) for the links before k, s_k = R(phi_k) p) gives its velocity and
acceleration (eqs. 16, 17, the paper's derivative of the matrix of eq. 12) and Jacobian (eq. 19, partial
velocities):

    dP/dt   = sum_m phid_m  perp(s_m)
    d2P/dt2 = sum_m (phidd_m perp(s_m) - phid_m^2 s_m)        perp([x, z]) = [-z, x]
    dP/dq_j = sum_{m >= j} perp(s_m) = perp(P - O_j)

The inverse (section 2.2: the tip position alone does not fix the joints, so the bucket angle phi is
prescribed) is closed form: wrist C = tip - l3 e(phi), the law of cosines in triangle A-B-C gives theta2
(the branch whose sign is that of the stick joint's range: theta2 < 0 for this shovel), then theta1, and
theta3 = phi - theta1 - theta2.

Every function takes a single sample (q.shape == (3,)) or a batch (..., 3) and returns the same leading
shape; there are no Python loops over samples.
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .arm import Arm
from .config import BODY_NAMES


class ReachError(ValueError):
    """A target the arm cannot reach: out of reach, joint limit or cylinder stroke.

    Attributes: ``index`` (flat sample index), ``reason`` (short category such as "too far", "too close",
    "joint limit", "stroke", "no assembly", "not finite"), ``name`` (joint or cylinder concerned, or the
    input holding a NaN/inf, else None), ``value``.
    """

    def __init__(self, index: int, reason: str, message: str, name: Optional[str] = None,
                 value: Optional[float] = None):
        self.index, self.reason, self.name, self.value = int(index), reason, name, value
        super().__init__(message)


# ------------------------------------------------------------------------------------ planar helpers
def unit(angle: np.ndarray) -> np.ndarray:
    """e(a) = [cos a, sin a], shape (..., 2)."""
    angle = np.asarray(angle, dtype=np.float64)
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def perp(v: np.ndarray) -> np.ndarray:
    """Rotation by +90 deg in the arm plane: [x, z] -> [-z, x] (d/dangle of a rotating vector)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def rotate(angle: np.ndarray, local_xz: np.ndarray) -> np.ndarray:
    """R(angle) @ local_xz for planar points, broadcasting (..., ) angles over (..., 2) points."""
    angle = np.asarray(angle, dtype=np.float64)
    local_xz = np.asarray(local_xz, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    x, z = local_xz[..., 0], local_xz[..., 1]
    return np.stack([c * x - s * z, s * x + c * z], axis=-1)


def link_angles(q: np.ndarray) -> np.ndarray:
    """Absolute link angles [phi1, phi2, phi3] = cumulative sums of q (..., 3)."""
    return np.cumsum(np.asarray(q, dtype=np.float64), axis=-1)


def body_index(body: str) -> int:
    """0 for base, 1 boom, 2 stick, 3 bucket (ValueError naming a wrong body)."""
    if body not in BODY_NAMES:
        raise ValueError(f"body {body!r}: must be one of {', '.join(BODY_NAMES)}")
    return BODY_NAMES.index(body)


def joint_origins(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Pins A, B, C (origins of the boom, stick and bucket frames) in base_link, shape (..., 3, 2)."""
    phi = link_angles(q)
    a = np.broadcast_to(arm.boom_foot, phi.shape[:-1] + (2,))
    b = a + arm.lengths[0] * unit(phi[..., 0])
    c = b + arm.lengths[1] * unit(phi[..., 1])
    return np.stack([a, b, c], axis=-2)


def _segments(arm: Arm, q: np.ndarray, body: str, local_xz) -> Tuple[np.ndarray, int]:
    """Segment vectors s_m (..., k, 2) from A to a point of body k (k = body index), and k."""
    k = body_index(body)
    phi = link_angles(q)
    local = np.asarray(local_xz, dtype=np.float64)
    shape = np.broadcast_shapes(phi.shape[:-1], local.shape[:-1])
    if k == 0:
        return np.zeros(shape + (0, 2)), 0
    segs = [arm.lengths[m] * unit(phi[..., m]) for m in range(k - 1)]
    segs.append(rotate(phi[..., k - 1], local))
    return np.stack([np.broadcast_to(s, shape + (2,)) for s in segs], axis=-2), k


def point_position(arm: Arm, q: np.ndarray, body: str, local_xz) -> np.ndarray:
    """Base_link [x, z] of the point ``local_xz`` of ``body`` ("base", "boom", "stick", "bucket"), eq. (12)."""
    segs, k = _segments(arm, q, body, local_xz)
    if k == 0:
        return np.broadcast_to(np.asarray(local_xz, dtype=np.float64), segs.shape[:-2] + (2,)).copy()
    return arm.boom_foot + segs.sum(axis=-2)


def point_jacobian(arm: Arm, q: np.ndarray, body: str, local_xz) -> np.ndarray:
    """d[x, z]/dq of a body point, shape (..., 2, 3) (eq. 19: partial velocities)."""
    segs, k = _segments(arm, q, body, local_xz)
    cols = np.zeros(segs.shape[:-2] + (2, 3))
    if k:
        # column j = sum of perp(s_m) over m >= j (cumulative sum from the tip end)
        cols[..., :k] = np.swapaxes(np.flip(np.cumsum(np.flip(perp(segs), -2), axis=-2), -2), -1, -2)
    return cols


def point_velocity(arm: Arm, q: np.ndarray, qd: np.ndarray, body: str, local_xz) -> np.ndarray:
    """d[x, z]/dt of a body point (eq. 16), shape (..., 2)."""
    segs, k = _segments(arm, q, body, local_xz)
    phid = link_angles(qd)[..., :k, None]
    return (phid * perp(segs)).sum(axis=-2)


def point_acceleration(arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, body: str,
                       local_xz) -> np.ndarray:
    """d2[x, z]/dt2 of a body point (eq. 17, with the centripetal terms), shape (..., 2)."""
    segs, k = _segments(arm, q, body, local_xz)
    phid = link_angles(qd)[..., :k, None]
    phidd = link_angles(qdd)[..., :k, None]
    return (phidd * perp(segs) - phid ** 2 * segs).sum(axis=-2)


# ------------------------------------------------------------------------------------- the bucket tip
def _tip_local(arm: Arm) -> np.ndarray:
    return np.array([arm.lengths[2], 0.0])


def transforms(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Homogeneous base_link -> boom, stick, bucket transforms (eqs. 7-11 with the offset A), (..., 3, 4, 4).

    3-D matrices in base_link axes: rotation by phi_k about -y, translation [O_x, 0, O_z]; identical to
    Pinocchio's ``data.oMi[joint_id].homogeneous`` of the three joints.
    """
    phi = link_angles(q)
    origins = joint_origins(arm, q)
    c, s = np.cos(phi), np.sin(phi)
    out = np.zeros(phi.shape + (4, 4))
    out[..., 0, 0], out[..., 0, 2] = c, -s
    out[..., 2, 0], out[..., 2, 2] = s, c
    out[..., 1, 1] = out[..., 3, 3] = 1.0
    out[..., 0, 3], out[..., 2, 3] = origins[..., 0], origins[..., 1]
    return out


def tip_position(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Bucket tip (cutting edge) [x, z] in base_link, eqs. (11)-(12) corrected, shape (..., 2)."""
    return point_position(arm, q, "bucket", _tip_local(arm))


def tip_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """d[x, z, phi]/dq of the tip, shape (..., 3, 3)."""
    jac_xz = point_jacobian(arm, q, "bucket", _tip_local(arm))
    ones = np.ones(jac_xz.shape[:-2] + (1, 3))
    return np.concatenate([jac_xz, ones], axis=-2)


def tip_velocity(arm: Arm, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Tip velocity [xd, zd] (eq. 16), shape (..., 2)."""
    return point_velocity(arm, q, qd, "bucket", _tip_local(arm))


def tip_acceleration(arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Tip acceleration [xdd, zdd] (eq. 17), shape (..., 2)."""
    return point_acceleration(arm, q, qd, qdd, "bucket", _tip_local(arm))


# ------------------------------------------------------------------------------------------- inverse
def wrap_to_limits(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Each angle shifted by a multiple of 2 pi into the 2 pi window centred on its joint range."""
    mid = 0.5 * (arm.joint_lower + arm.joint_upper)
    return mid + np.mod(np.asarray(q, dtype=np.float64) - mid + np.pi, 2.0 * np.pi) - np.pi


def elbow_sign(arm: Arm) -> float:
    """Sign of theta2 on the IK branch: that of the middle of the stick joint's range (-1 for the shovel)."""
    return -1.0 if arm.joint_lower[1] + arm.joint_upper[1] < 0 else 1.0


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0]) if mask.any() else -1


def limit_violation(arm: Arm, q: np.ndarray) -> Optional[Tuple[int, int]]:
    """(flat sample index, joint index) of the first joint angle outside its limits, or None."""
    flat = np.asarray(q, dtype=np.float64).reshape(-1, 3)
    bad = (flat < arm.joint_lower) | (flat > arm.joint_upper)
    index = _first(bad.any(axis=1))
    return None if index < 0 else (index, int(np.flatnonzero(bad[index])[0]))


def check_finite(describe, **arrays: np.ndarray) -> None:
    """ReachError (reason "not finite") for the first sample holding a NaN or inf in any of ``arrays``
    (each (N, ...) with the same leading N), naming the array: a NaN compares False with every bound, so
    without this check it would pass the reach, stroke and limit checks and come out as NaN angles."""
    for name, values in arrays.items():
        flat = np.asarray(values, dtype=np.float64)
        flat = flat.reshape(flat.shape[0], -1) if flat.ndim else flat.reshape(1, 1)
        index = _first(~np.isfinite(flat).all(axis=1))
        if index >= 0:
            raise ReachError(index, "not finite", f"{describe(index)}: {name} = "
                             f"{np.array2string(flat[index], precision=6)}: must be finite", name, None)


def check_joint_limits(arm: Arm, q: np.ndarray, describe) -> None:
    """ReachError (reason "joint limit") for the first sample outside the joint limits.

    ``describe(index)`` gives the message prefix of that sample, e.g. "point 3 (x=..., z=...)".
    """
    hit = limit_violation(arm, q)
    if hit is None:
        return
    index, j = hit
    value = float(np.asarray(q).reshape(-1, 3)[index, j])
    name = arm.joint_names[j]
    raise ReachError(index, "joint limit",
                     f"{describe(index)}: out of reach: {name} = {value:.6g} rad outside its limits "
                     f"[{arm.joint_lower[j]:.6g}, {arm.joint_upper[j]:.6g}] rad (joint limit)", name, value)


def inverse(arm: Arm, tip_xz: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Joint angles q (..., 3) putting the tip at ``tip_xz`` (..., 2) with bucket angle ``phi`` (...,).

    Closed form (wrist, law of cosines); ReachError for the first sample that is too far, too close
    or outside the joint limits.
    """
    tip = np.asarray(tip_xz, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    shape = np.broadcast_shapes(tip.shape[:-1], phi.shape)
    tip = np.broadcast_to(tip, shape + (2,))
    phi = np.broadcast_to(phi, shape)
    l1, l2, l3 = arm.lengths
    wrist = tip - l3 * unit(phi) - arm.boom_foot
    r = np.hypot(wrist[..., 0], wrist[..., 1])
    cos2 = (r ** 2 - l1 ** 2 - l2 ** 2) / (2.0 * l1 * l2)

    def describe(i: int) -> str:
        x, z = tip.reshape(-1, 2)[i]
        return f"point {i} (x={x:.6g}, z={z:.6g}, pitch={phi.reshape(-1)[i]:.6g})"

    check_finite(describe, tip_xz=tip.reshape(-1, 2), phi=phi.reshape(-1))
    flat_r = r.reshape(-1)
    failures = [(index, reason, bound, relation) for index, reason, bound, relation in (
        (_first(flat_r > l1 + l2), "too far", l1 + l2, "more than l1 + l2"),
        (_first(flat_r < abs(l1 - l2)), "too close", abs(l1 - l2), "less than |l1 - l2|")) if index >= 0]
    if failures:
        index, reason, bound, relation = min(failures)
        raise ReachError(index, reason,
                         f"{describe(index)}: out of reach: the wrist (pin C) is {flat_r[index]:.6g} m from "
                         f"the boom foot, {relation} = {bound:.6g} m ({reason})", None, float(flat_r[index]))

    theta2 = elbow_sign(arm) * np.arccos(np.clip(cos2, -1.0, 1.0))
    theta1 = np.arctan2(wrist[..., 1], wrist[..., 0]) - np.arctan2(l2 * np.sin(theta2), l1 + l2 * np.cos(theta2))
    theta3 = phi - theta1 - theta2
    q = wrap_to_limits(arm, np.stack([theta1, theta2, theta3], axis=-1))
    check_joint_limits(arm, q, describe)
    return q


def solve_batched(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve matrix @ x = rhs for (..., n, n) matrices and (..., n) right-hand sides."""
    return np.linalg.solve(matrix, rhs[..., None])[..., 0]


def inverse_motion(arm: Arm, tip_xz, tip_vel, tip_acc, phi, phid, phidd
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) from tip position/velocity/acceleration and bucket angle and its rates.

    qd = J^-1 [v; phid],  qdd = J^-1 ([a; phidd] - Jdot qd)  with J = d[x, z, phi]/dq (tip_jacobian);
    Jdot qd is the velocity-product part of eq. (17) (phi is linear in q, so its row is zero).
    """
    q = inverse(arm, tip_xz, phi)
    jac = tip_jacobian(arm, q)
    shape = q.shape[:-1]
    vel = np.broadcast_to(np.asarray(tip_vel, dtype=np.float64), shape + (2,))
    acc = np.broadcast_to(np.asarray(tip_acc, dtype=np.float64), shape + (2,))
    phid = np.broadcast_to(np.asarray(phid, dtype=np.float64), shape)
    phidd = np.broadcast_to(np.asarray(phidd, dtype=np.float64), shape)
    check_finite(lambda i: f"point {i}", tip_vel=vel.reshape(-1, 2), tip_acc=acc.reshape(-1, 2),
                 phid=phid.reshape(-1), phidd=phidd.reshape(-1))
    qd = solve_batched(jac, np.concatenate([vel, phid[..., None]], axis=-1))
    bias = tip_acceleration(arm, q, qd, np.zeros_like(qd))
    qdd = solve_batched(jac, np.concatenate([acc - bias, phidd[..., None]], axis=-1))
    return q, qd, qdd
