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

    dP/dt   = sum_m phid_m  perp(s_m)                      = dO_k/dt + phid_k perp(R(phi_k) p)
    d2P/dt2 = sum_m (phidd_m perp(s_m) - phid_m^2 s_m)     = d2O_k/dt2 + phidd_k perp(R p) - phid_k^2 R p
    dP/dq_j = sum_{m >= j} perp(s_m) = perp(P - O_j)        perp([x, z]) = [-z, x]

(the right-hand forms are what is computed: the pins' velocities and accelerations once, then any point).

Speed: every formula works on :class:`Chain`, which holds the pins, the link angles and their cosines and
sines as *columns* (one array per quantity with the batch's leading shape, computed once and reused by the
forward kinematics, the Jacobians, the cylinders and the dynamics), or as plain floats for a single sample
given as Python floats (the force condition's time stepper: ``math``, no numpy overhead). Small systems
are solved per sample in closed form over columns, not by batched LAPACK: the tip's rates as a 2x2 system
in the link rates (Cramer's rule, :func:`inverse_motion_chain`), the cylinders' lower-triangular Jacobian
by substitution (:func:`solve_lower_triangular`).

The inverse (section 2.2: the tip position alone does not fix the joints, so the bucket angle phi is
prescribed) is closed form: wrist C = tip - l3 e(phi), the law of cosines in triangle A-B-C gives theta2
(the branch whose sign is that of the stick joint's range: theta2 < 0 for this shovel), then theta1, and
theta3 = phi - theta1 - theta2. The same triangle gives e(phi1) and e(phi2) algebraically, and e(phi3) =
e(phi) is known: the Chain of the inverse evaluates no trigonometric function again.

Every function takes a single sample (q.shape == (3,)) or a batch (..., 3) and returns the same leading
shape; there are no Python loops over samples.
"""
from __future__ import annotations

import math
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from .arm import Arm
from .config import BODY_NAMES

#: A per-sample quantity: an array of the batch's leading shape, or a plain float when one sample is given
#: as Python floats (the scalar fast path: ``math`` instead of numpy, no array overhead). The plain float
#: 0.0 also stands for a column that is zero by structure (e.g. dP/dq_j of a point the joint does not move).
Column = Union[float, np.ndarray]
#: A planar vector (x, z) of columns.
Pair = Tuple[Column, Column]
#: A 3x3 matrix of columns, row by row.
Matrix3 = Sequence[Sequence[Column]]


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


def body_index(body: str) -> int:
    """0 for base, 1 boom, 2 stick, 3 bucket (ValueError naming a wrong body)."""
    if body not in BODY_NAMES:
        raise ValueError(f"body {body!r}: must be one of {', '.join(BODY_NAMES)}")
    return BODY_NAMES.index(body)


# ---------------------------------------------------------------------------------- column arithmetic
class _ScalarMath:
    """The functions the column code needs, for plain floats, under their numpy names."""

    cos, sin, sqrt, arctan2, arccos = math.cos, math.sin, math.sqrt, math.atan2, math.acos


def column_math(value: Column):
    """``math`` functions for a plain float, numpy for arrays and numpy scalars (same rounding as a batch)."""
    return _ScalarMath if type(value) is float else np


class _Zero:
    """A column that is zero by structure (dP/dq_j of a point that joint j does not move, the velocity of a
    fixed point): arithmetic with it is free, so the same formulas serve arrays and plain floats without
    computing products known to vanish. numpy defers to it (``__array_ufunc__ = None``)."""

    __slots__ = ()
    __array_ufunc__ = None

    def __add__(self, other):
        return other

    __radd__ = __add__

    def __sub__(self, other):
        return -other

    def __rsub__(self, other):
        return other

    def __mul__(self, other):
        return self

    __rmul__ = __mul__
    __truediv__ = __mul__

    def __neg__(self):
        return self

    def __repr__(self) -> str:
        return "ZERO"


#: The structural zero column.
ZERO = _Zero()


def stack_columns(columns: Sequence[Column], shape: Tuple[int, ...]) -> np.ndarray:
    """Columns -> one array ``shape + (len(columns),)`` (plain floats and ZERO broadcast)."""
    out = np.empty(tuple(shape) + (len(columns),))
    for k, column in enumerate(columns):
        out[..., k] = 0.0 if column is ZERO else column
    return out


def stack_matrix(rows: Matrix3, shape: Tuple[int, ...]) -> np.ndarray:
    """A matrix of columns -> one array ``shape + (rows, cols)``."""
    out = np.empty(tuple(shape) + (len(rows), len(rows[0])))
    for i, row in enumerate(rows):
        for j, column in enumerate(row):
            out[..., i, j] = 0.0 if column is ZERO else column
    return out


def transpose(rows: Matrix3) -> List[List[Column]]:
    """The transposed matrix of columns."""
    return [list(column) for column in zip(*rows)]


def matrix_vector(rows: Matrix3, x: Sequence[Column]) -> List[Column]:
    """M x for a 3x3 matrix of columns."""
    return [row[0] * x[0] + row[1] * x[1] + row[2] * x[2] for row in rows]


def solve_lower_triangular(rows: Matrix3, rhs: Sequence[Column], transposed: bool = False,
                           out: Optional[np.ndarray] = None) -> List[Column]:
    """x (3 columns) with ``L x = rhs``, or ``L^T x = rhs`` when ``transposed``, for a lower-triangular 3x3
    matrix of columns (the entries above the diagonal are not read), by substitution; ZERO entries cost
    nothing. ``out``: an array ``shape + (3,)`` to write x into (the columns returned are then its views)."""
    x: List[Column] = [ZERO, ZERO, ZERO]
    order = (2, 1, 0) if transposed else (0, 1, 2)
    for i in order:
        value = rhs[i]
        for j in order[:order.index(i)]:             # the unknowns already found
            entry = rows[j][i] if transposed else rows[i][j]
            value = value - entry * x[j]
        x[i] = value / rows[i][i] if out is None else np.divide(value, rows[i][i], out=out[..., i])
    return x


# ------------------------------------------------------------------------------------ the chain at q
class Chain:
    """The arm at joint angles q, each quantity computed once and reused by every formula of this module,
    of ``cylinders`` and of ``dynamics``: the joint and link angles with their cosines and sines, the pins
    A, B, C (eqs. 10-11) with the segments s1 = B - A, s2 = C - B between them and, after
    :meth:`set_motion`, the link rates and accelerations and the pins' accelerations (eqs. 16-17; their
    velocities and the link angles are computed when first asked for).

    Everything is held as columns (:data:`Column`); bodies are numbered 0 base, 1 boom, 2 stick, 3 bucket,
    and joint j (0..2) turns body j + 1 and everything after it about the pin ``origin[j + 1]``.
    ``q``: an array (..., 3) or three plain floats; ``Chain(arm)`` starts with no link and
    :meth:`add_link` extends it joint by joint (the sequential inverse of ``cylinders``).

    The link angles phi_k are sums of joint angles; their cosines and sines follow from those of the
    joint angles by the angle-addition formulas, so the trigonometric functions run once per joint (or not
    at all when the caller hands them over: ``link_cos_sin``, per link (cos phi_k, sin phi_k)).
    """

    def __init__(self, arm: Arm, q: Optional[Union[np.ndarray, Sequence[float]]] = None,
                 link_cos_sin: Optional[Sequence[Pair]] = None):
        self.arm = arm
        self.lengths: Tuple[float, float, float] = tuple(arm.lengths.tolist())
        self.math = np
        self.shape: Tuple[int, ...] = ()
        self.theta: List[Column] = []
        self._angle: List[Column] = [0.0]            # per body: base 0, then phi1, phi2, phi3 (see angle)
        self.cos: List[Column] = [1.0]
        self.sin: List[Column] = [ZERO]
        ax, az = arm.boom_foot.tolist()
        self.origin: List[Pair] = [(0.0, 0.0), (ax, az)]
        self.segment: List[Pair] = [(ZERO, ZERO)]    # per body k = 1, 2: s_k = origin[k + 1] - origin[k]
        self.joint_rates: Optional[List[Column]] = None
        self.joint_accels: Optional[List[Column]] = None
        self.rate: Optional[List[Column]] = None
        self.rate_squared: Optional[List[Column]] = None
        self.accel: Optional[List[Column]] = None
        self.origin_acceleration: Optional[List[Pair]] = None
        self._origin_velocity: Optional[List[Pair]] = None
        self._motion_arrays: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]] = None
        self._levers: dict = {}
        if q is not None:
            columns = [q[..., k] for k in range(3)] if isinstance(q, np.ndarray) else q
            for k, theta in enumerate(columns):
                self.add_link(theta, None if link_cos_sin is None else link_cos_sin[k])

    # ------------------------------------------------------------------ construction
    def add_link(self, theta: Column, link_cos_sin: Optional[Pair] = None) -> None:
        """Append the next joint angle (boom, then stick, then bucket). ``link_cos_sin``: the cosine and sine
        of the link's absolute angle phi_k when the caller already has them (the inverse kinematics),
        else they follow from those of theta."""
        k = len(self.theta)
        if k == 0:
            self.math = column_math(theta)
            self.shape = np.shape(theta)
        self.theta.append(theta)
        if link_cos_sin is not None:
            link_cos, link_sin = link_cos_sin
        else:
            c, s = self.math.cos(theta), self.math.sin(theta)
            if k == 0:
                link_cos, link_sin = c, s
            else:
                parent_cos, parent_sin = self.cos[k], self.sin[k]
                link_cos, link_sin = parent_cos * c - parent_sin * s, parent_sin * c + parent_cos * s
        self.cos.append(link_cos)
        self.sin.append(link_sin)
        if k < 2:                                    # the pin of the next body: B (eq. 10), C (eq. 11)
            ox, oz = self.origin[k + 1]
            length = self.lengths[k]
            sx, sz = length * link_cos, length * link_sin
            self.segment.append((sx, sz))
            self.origin.append((ox + sx, oz + sz))

    def set_motion(self, qd, qdd=None) -> "Chain":
        """Set joint rates qd and accelerations qdd (arrays (..., 3) or three columns; qdd None: zero, the
        velocity-product terms alone); returns the chain."""
        accels = ([ZERO] * 3 if qdd is None else
                  [qdd[..., k] for k in range(3)] if isinstance(qdd, np.ndarray) else list(qdd))
        if qd is not self.joint_rates:               # the same rates again (new accelerations): keep their part
            rates = [qd[..., k] for k in range(3)] if isinstance(qd, np.ndarray) else list(qd)
            w1 = rates[0]
            w2 = w1 + rates[1]
            self.set_link_rates(qd if isinstance(qd, list) else rates, [ZERO, w1, w2, w2 + rates[2]])
        a1 = accels[0]
        a2 = a1 + accels[1]
        return self.set_link_accelerations(accels, [ZERO, a1, a2, a2 + accels[2]])

    def set_link_rates(self, joint_rates: List[Column], link_rates: List[Column]) -> "Chain":
        """Set the joint rates and the link rates phid_k (per body, base ZERO first) that go with them, when
        the caller has both (:meth:`set_motion` sums the joint rates; the inverse kinematics solves for
        the link rates); the accelerations must be set next (:meth:`set_link_accelerations`)."""
        self.joint_rates, self.rate = joint_rates, link_rates
        self.rate_squared = [w * w for w in link_rates]   # the centripetal factor of every eq. (17)
        self._origin_velocity = None
        return self

    def set_link_accelerations(self, joint_accels: List[Column], link_accels: List[Column]) -> "Chain":
        """Set the joint accelerations and the link accelerations phidd_k that go with them (see
        :meth:`set_link_rates`); the pins' accelerations follow (eq. 17)."""
        self.joint_accels, self.accel = joint_accels, link_accels
        acceleration = [(ZERO, ZERO), (ZERO, ZERO)]
        for body in (1, 2):                          # pin of body + 1 = origin + s_body (eq. 17)
            w2, alpha, (sx, sz) = self.rate_squared[body], self.accel[body], self.segment[body]
            ax, az = acceleration[body]
            acceleration.append((ax - alpha * sz - w2 * sx, az + alpha * sx - w2 * sz))
        self.origin_acceleration = acceleration
        self._motion_arrays = None
        return self

    @property
    def angle(self) -> List[Column]:
        """The link angles per body: base 0, then phi1, phi2, phi3 (sums of the joint angles so far),
        computed on first use."""
        angles = self._angle
        for theta in self.theta[len(angles) - 1:]:
            angles.append(theta if len(angles) == 1 else angles[-1] + theta)
        return angles

    @property
    def origin_velocity(self) -> Optional[List[Pair]]:
        """The pins' velocities (eq. 16), computed on first use once the rates are set."""
        if self._origin_velocity is None and self.rate is not None:
            velocity = [(ZERO, ZERO), (ZERO, ZERO)]
            for body in (1, 2):                      # pin of body + 1 = origin + s_body (eq. 16)
                w, (sx, sz), (vx, vz) = self.rate[body], self.segment[body], velocity[body]
                velocity.append((vx - w * sz, vz + w * sx))
            self._origin_velocity = velocity
        return self._origin_velocity

    def motion_arrays(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd as arrays ``shape + (3,)`` of a batch chain with its motion set, stacked once per
        motion (:meth:`set_motion` starts over) and shared by every caller."""
        if self._motion_arrays is None:
            self._motion_arrays = tuple(stack_columns(columns, self.shape) for columns in
                                        (self.theta, self.joint_rates, self.joint_accels))
        return self._motion_arrays

    def share_motion_arrays(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        """Hand over q, qd, qdd arrays ``shape + (3,)`` whose columns are the chain's joint angles, rates
        and accelerations, so that :meth:`motion_arrays` returns them instead of stacking copies."""
        self._motion_arrays = (q, qd, qdd)

    # ------------------------------------------------------------------ points of the bodies
    def lever(self, body: int, local, cache: bool = True) -> Pair:
        """R(phi_body) p: the point ``local`` of ``body`` from the body's origin, in base_link axes (a body
        point's lever can be computed once and handed to the methods below). The lever of a fixed point
        given as a pair of floats (the tip, a centre of mass) is computed once per chain and reused (a
        body's angle does not change once its link is added), unless ``cache`` is False (a lever needed
        once, e.g. a cylinder mount's: ``cylinders.CylinderMap`` keeps what it derives from it)."""
        if isinstance(local, np.ndarray):
            return self._rotate(body, local[..., 0], local[..., 1])
        if not cache:
            return self._rotate(body, *local)
        key = (body, *local)
        lever = self._levers.get(key)
        if lever is None:
            lever = self._levers[key] = self._rotate(body, *local)
        return lever

    def _rotate(self, body: int, x, z) -> Pair:
        c, s = self.cos[body], self.sin[body]
        return c * x - s * z, s * x + c * z

    def point(self, body: int, local, lever: Optional[Pair] = None) -> Pair:
        """Base_link (x, z) of the point ``local`` ([x, z] in the body frame) of ``body`` (eq. 12)."""
        if body == 0:
            return (local[..., 0], local[..., 1]) if isinstance(local, np.ndarray) else tuple(local)
        (ox, oz), (rx, rz) = self.origin[body], self.lever(body, local) if lever is None else lever
        return ox + rx, oz + rz

    def point_velocity(self, body: int, local, lever: Optional[Pair] = None) -> Pair:
        """d(x, z)/dt of a body point (eq. 16): the origin's velocity + phid_body perp(R p)."""
        if body == 0:
            return ZERO, ZERO
        (vx, vz), w = self.origin_velocity[body], self.rate[body]
        rx, rz = self.lever(body, local) if lever is None else lever
        return vx - w * rz, vz + w * rx

    def point_acceleration(self, body: int, local, lever: Optional[Pair] = None) -> Pair:
        """d2(x, z)/dt2 of a body point (eq. 17): the origin's + phidd perp(R p) - phid^2 R p."""
        if body == 0:
            return ZERO, ZERO
        (ax, az), w2, alpha = self.origin_acceleration[body], self.rate_squared[body], self.accel[body]
        rx, rz = self.lever(body, local) if lever is None else lever
        return ax - alpha * rz - w2 * rx, az + alpha * rx - w2 * rz

    def point_jacobian(self, body: int, local, point: Optional[Pair] = None) -> List[Pair]:
        """d(x, z)/dq_j of a body point for j = 0, 1, 2 (eq. 19): perp(P - O_j) for the joints before the
        body, ZERO after it. ``point``: P if already known."""
        px, pz = self.point(body, local) if point is None else point
        columns: List[Pair] = []
        for j in range(3):
            if j < body:
                ox, oz = self.origin[j + 1]
                columns.append((oz - pz, px - ox))
            else:
                columns.append((ZERO, ZERO))
        return columns


def point_array(chain: Chain, body: int, local: Tuple[float, float]) -> np.ndarray:
    """Base_link (x, z) of a fixed body point of a batch chain as one array ``chain.shape + (2,)`` (eq. 12),
    written in place (what ``stack_columns(chain.point(body, local), chain.shape)`` gives)."""
    (ox, oz), (rx, rz) = chain.origin[body], chain.lever(body, local)
    out = np.empty(chain.shape + (2,))
    np.add(ox, rx, out=out[..., 0])
    np.add(oz, rz, out=out[..., 1])
    return out


def tip_local(arm: Arm) -> Tuple[float, float]:
    """The cutting edge in the bucket frame: (l3, 0)."""
    return float(arm.lengths[2]), 0.0


def _local_array(local_xz) -> np.ndarray:
    return np.asarray(local_xz, dtype=np.float64)


def _leading_shape(chain: Chain, local: np.ndarray) -> Tuple[int, ...]:
    return np.broadcast_shapes(chain.shape, local.shape[:-1])


def joint_origins(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Pins A, B, C (origins of the boom, stick and bucket frames) in base_link, shape (..., 3, 2)."""
    chain = Chain(arm, np.asarray(q, dtype=np.float64))
    return stack_matrix(chain.origin[1:], chain.shape)


def point_position(arm: Arm, q: np.ndarray, body: str, local_xz) -> np.ndarray:
    """Base_link [x, z] of the point ``local_xz`` of ``body`` ("base", "boom", "stick", "bucket"), eq. (12)."""
    k, local = body_index(body), _local_array(local_xz)
    chain = Chain(arm, np.asarray(q, dtype=np.float64))
    return stack_columns(chain.point(k, local), _leading_shape(chain, local))


def point_jacobian(arm: Arm, q: np.ndarray, body: str, local_xz) -> np.ndarray:
    """d[x, z]/dq of a body point, shape (..., 2, 3) (eq. 19: partial velocities)."""
    k, local = body_index(body), _local_array(local_xz)
    chain = Chain(arm, np.asarray(q, dtype=np.float64))
    return stack_matrix(transpose(chain.point_jacobian(k, local)), _leading_shape(chain, local))


def point_velocity(arm: Arm, q: np.ndarray, qd: np.ndarray, body: str, local_xz) -> np.ndarray:
    """d[x, z]/dt of a body point (eq. 16), shape (..., 2)."""
    k, local = body_index(body), _local_array(local_xz)
    chain = Chain(arm, np.asarray(q, dtype=np.float64)).set_motion(np.asarray(qd, dtype=np.float64))
    shape = np.broadcast_shapes(_leading_shape(chain, local), np.shape(qd)[:-1])
    return stack_columns(chain.point_velocity(k, local), shape)


def point_acceleration(arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, body: str,
                       local_xz) -> np.ndarray:
    """d2[x, z]/dt2 of a body point (eq. 17, with the centripetal terms), shape (..., 2)."""
    k, local = body_index(body), _local_array(local_xz)
    chain = Chain(arm, np.asarray(q, dtype=np.float64)).set_motion(np.asarray(qd, dtype=np.float64),
                                                                   np.asarray(qdd, dtype=np.float64))
    shape = np.broadcast_shapes(_leading_shape(chain, local), np.shape(qd)[:-1], np.shape(qdd)[:-1])
    return stack_columns(chain.point_acceleration(k, local), shape)


# ------------------------------------------------------------------------------------- the bucket tip
def transforms(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Homogeneous base_link -> boom, stick, bucket transforms (eqs. 7-11 with the offset A), (..., 3, 4, 4).

    3-D matrices in base_link axes: rotation by phi_k about -y, translation [O_x, 0, O_z]; identical to
    Pinocchio's ``data.oMi[joint_id].homogeneous`` of the three joints.
    """
    chain = Chain(arm, np.asarray(q, dtype=np.float64))
    out = np.zeros(chain.shape + (3, 4, 4))
    for k in range(3):
        c, s = chain.cos[k + 1], chain.sin[k + 1]
        frame = out[..., k, :, :]
        frame[..., 0, 0], frame[..., 0, 2] = c, -s
        frame[..., 2, 0], frame[..., 2, 2] = s, c
        frame[..., 1, 1] = frame[..., 3, 3] = 1.0
        frame[..., 0, 3], frame[..., 2, 3] = chain.origin[k + 1]
    return out


def tip_jacobian_rows(chain: Chain) -> List[List[Column]]:
    """d[x, z, phi]/dq of the tip as rows of columns (phi = theta1 + theta2 + theta3: a row of ones)."""
    return transpose(chain.point_jacobian(3, tip_local(chain.arm))) + [[1.0, 1.0, 1.0]]


def tip_position(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Bucket tip (cutting edge) [x, z] in base_link, eqs. (11)-(12) corrected, shape (..., 2)."""
    return point_position(arm, q, "bucket", tip_local(arm))


def tip_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """d[x, z, phi]/dq of the tip, shape (..., 3, 3)."""
    chain = Chain(arm, np.asarray(q, dtype=np.float64))
    return stack_matrix(tip_jacobian_rows(chain), chain.shape)


def tip_velocity(arm: Arm, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Tip velocity [xd, zd] (eq. 16), shape (..., 2)."""
    return point_velocity(arm, q, qd, "bucket", tip_local(arm))


def tip_acceleration(arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Tip acceleration [xdd, zdd] (eq. 17), shape (..., 2)."""
    return point_acceleration(arm, q, qd, qdd, "bucket", tip_local(arm))


# ------------------------------------------------------------------------------------------- inverse
def _wrap(angle, mid):
    shifted = angle - mid + np.pi                    # in [0, 2 pi) for an angle inside the window
    if np.all((shifted >= 0.0) & (shifted < 2.0 * np.pi)):
        return mid + shifted - np.pi                 # what the mod form gives there (its mod is exact)
    return mid + np.mod(shifted, 2.0 * np.pi) - np.pi


def wrap_to_limits(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Each angle shifted by a multiple of 2 pi into the 2 pi window centred on its joint range."""
    return _wrap(np.asarray(q, dtype=np.float64), 0.5 * (arm.joint_lower + arm.joint_upper))


def wrap_joint(arm: Arm, j: int, theta: Column) -> Column:
    """wrap_to_limits for the angle of joint j alone."""
    return _wrap(theta, 0.5 * (arm.joint_lower[j] + arm.joint_upper[j]))


def elbow_sign(arm: Arm) -> float:
    """Sign of theta2 on the IK branch: that of the middle of the stick joint's range (-1 for the shovel)."""
    return -1.0 if arm.joint_lower[1] + arm.joint_upper[1] < 0 else 1.0


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0]) if mask.any() else -1


def limit_violation(arm: Arm, q: np.ndarray) -> Optional[Tuple[int, int]]:
    """(flat sample index, joint index) of the first joint angle outside its limits, or None."""
    flat = np.asarray(q, dtype=np.float64).reshape(-1, 3)
    bad = (flat < arm.joint_lower) | (flat > arm.joint_upper)
    if not bad.any():
        return None
    index = _first(bad.any(axis=1))
    return None if index < 0 else (index, int(np.flatnonzero(bad[index])[0]))


def check_finite(describe, **arrays: np.ndarray) -> None:
    """ReachError (reason "not finite") for the first sample holding a NaN or inf in any of ``arrays``
    (each (N, ...) with the same leading N), naming the array: a NaN compares False with every bound, so
    without this check it would pass the reach, stroke and limit checks and come out as NaN angles."""
    for name, values in arrays.items():
        flat = np.asarray(values, dtype=np.float64)
        flat = flat.reshape(flat.shape[0], -1) if flat.ndim else flat.reshape(1, 1)
        finite = np.isfinite(flat)
        if finite.all():
            continue
        index = _first(~finite.all(axis=1))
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

    Closed form (wrist, law of cosines); ReachError for the first sample that is not finite, too far,
    too close or outside the joint limits.
    """
    return _inverse(arm, tip_xz, phi)[0]


def _inverse(arm: Arm, tip_xz, phi) -> Tuple[np.ndarray, Tuple[Pair, Pair, Pair]]:
    """:func:`inverse`, and the cosines and sines of the three link angles phi1, phi2, phi3 at q, which the
    closed form gives without evaluating them again from q (for :class:`Chain`)."""
    tip = np.asarray(tip_xz, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    shape = np.broadcast_shapes(tip.shape[:-1], phi.shape)
    tip = np.broadcast_to(tip, shape + (2,))
    phi = np.broadcast_to(phi, shape)

    def describe(i: int) -> str:
        x, z = tip.reshape(-1, 2)[i]
        return f"point {i} (x={x:.6g}, z={z:.6g}, pitch={phi.reshape(-1)[i]:.6g})"

    check_finite(describe, tip_xz=tip.reshape(-1, 2), phi=phi.reshape(-1))
    l1, l2, l3 = (float(v) for v in arm.lengths)
    ax, az = (float(v) for v in arm.boom_foot)
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    wrist_x = tip[..., 0] - l3 * cos_phi - ax
    wrist_z = tip[..., 1] - l3 * sin_phi - az
    r = np.sqrt(wrist_x * wrist_x + wrist_z * wrist_z)
    r_squared = r * r
    cos2 = (r_squared - (l1 ** 2 + l2 ** 2)) / (2.0 * l1 * l2)
    flat_r = r.reshape(-1)
    failures = [(index, reason, bound, relation) for index, reason, bound, relation in (
        (_first(flat_r > l1 + l2), "too far", l1 + l2, "more than l1 + l2"),
        (_first(flat_r < abs(l1 - l2)), "too close", abs(l1 - l2), "less than |l1 - l2|")) if index >= 0]
    if failures:
        index, reason, bound, relation = min(failures)
        raise ReachError(index, reason,
                         f"{describe(index)}: out of reach: the wrist (pin C) is {flat_r[index]:.6g} m from "
                         f"the boom foot, {relation} = {bound:.6g} m ({reason})", None, float(flat_r[index]))

    cos2 = np.clip(cos2, -1.0, 1.0)
    q = np.empty(shape + (3,))
    theta1, theta2, theta3 = q[..., 0], q[..., 1], q[..., 2]
    sign = elbow_sign(arm)
    np.multiply(sign, np.arccos(cos2), out=theta2)
    sin2 = np.sqrt((1.0 - cos2) * (1.0 + cos2))     # |sin theta2| ((1 - cos2) exact: accurate near 0 too)
    # the wrist in the boom frame is (l1 + l2 cos2, l2 sin2) = r e(beta), in base_link r e(alpha), and
    # theta1 = alpha - beta: e(theta1) = (e(alpha) . e(beta), e(beta) x e(alpha)) without trigonometry
    along, across = l1 + l2 * cos2, (sign * l2) * sin2
    sin2 = sin2 if sign > 0.0 else -sin2
    inverse_r_squared = 1.0 / r_squared
    cos1 = (wrist_x * along + wrist_z * across) * inverse_r_squared
    sin1 = (wrist_z * along - wrist_x * across) * inverse_r_squared
    np.arctan2(sin1, cos1, out=theta1)
    np.subtract(phi - theta1, theta2, out=theta3)
    link_cos_sin = ((cos1, sin1), (cos1 * cos2 - sin1 * sin2, sin1 * cos2 + cos1 * sin2), (cos_phi, sin_phi))
    _wrap_and_check_limits(arm, q, describe)
    return q, link_cos_sin


def _wrap_and_check_limits(arm: Arm, q: np.ndarray, describe) -> None:
    """:func:`wrap_to_limits` of q in place, then :func:`check_joint_limits`. A column already inside its
    joint limits is inside its 2 pi window too (a joint range is narrower than 2 pi) and is kept as it is;
    a column that is not takes the general path (the wrap, then the first sample outside the limits)."""
    if q.size == 0:
        return
    inside = [arm.joint_lower[j] <= q[..., j].min() and q[..., j].max() <= arm.joint_upper[j]
              and arm.joint_upper[j] - arm.joint_lower[j] < 2.0 * np.pi for j in range(3)]
    if all(inside):
        return
    q[...] = wrap_to_limits(arm, q)
    check_joint_limits(arm, q, describe)


def inverse_motion_chain(arm: Arm, tip_xz, tip_vel, tip_acc, phi, phid, phidd) -> Tuple[np.ndarray, Chain]:
    """q (..., 3) and the Chain at q with qd and qdd set, from the tip's motion (see :func:`inverse_motion`).

    The rates come from eq. (16) written with the link rates phid_k = theta1d + ... + theta_kd and the
    segments s1 = B - A, s2 = C - B, s3 = tip - C: the tip velocity is v = sum_k phid_k perp(s_k) with
    phid_3 = phid given, so (phid_1, phid_2) solve the 2x2 system phid_1 perp(s1) + phid_2 perp(s2) = u,
    u = v - phid perp(s3), by Cramer's rule: phid_1 = u . s2 / D, phid_2 = -u . s1 / D, D = s1 x s2
    = l1 l2 sin(theta2) (the tip Jacobian's determinant). Eq. (17), a = sum_k (phidd_k perp(s_k) - phid_k^2
    s_k), gives the link accelerations by the same system with u = a - phidd perp(s3) + sum_k phid_k^2 s_k.
    The joint rates are the differences of the link rates.
    """
    q, link_cos_sin = _inverse(arm, tip_xz, phi)
    shape = q.shape[:-1]
    vel = np.broadcast_to(np.asarray(tip_vel, dtype=np.float64), shape + (2,))
    acc = np.broadcast_to(np.asarray(tip_acc, dtype=np.float64), shape + (2,))
    phid = np.broadcast_to(np.asarray(phid, dtype=np.float64), shape)
    phidd = np.broadcast_to(np.asarray(phidd, dtype=np.float64), shape)
    check_finite(lambda i: f"point {i}", tip_vel=vel.reshape(-1, 2), tip_acc=acc.reshape(-1, 2),
                 phid=phid.reshape(-1), phidd=phidd.reshape(-1))
    chain = Chain(arm, q, link_cos_sin)
    (s1x, s1z), (s2x, s2z) = chain.segment[1], chain.segment[2]
    s3x, s3z = chain.lever(3, tip_local(arm))
    inverse_d = 1.0 / (s1x * s2z - s1z * s2x)

    def link_rates(ux, uz) -> Tuple[np.ndarray, np.ndarray]:
        return (ux * s2x + uz * s2z) * inverse_d, (ux * s1x + uz * s1z) * -inverse_d

    qd, qdd = np.empty(shape + (3,)), np.empty(shape + (3,))
    w1, w2 = link_rates(vel[..., 0] + phid * s3z, vel[..., 1] - phid * s3x)
    rates = _differences(qd, w1, w2, phid)
    chain.set_link_rates(rates, [ZERO, w1, w2, phid])
    _, square1, square2, square3 = chain.rate_squared
    a1, a2 = link_rates(acc[..., 0] + phidd * s3z + square1 * s1x + square2 * s2x + square3 * s3x,
                        acc[..., 1] - phidd * s3x + square1 * s1z + square2 * s2z + square3 * s3z)
    chain.set_link_accelerations(_differences(qdd, a1, a2, phidd), [ZERO, a1, a2, phidd])
    chain.share_motion_arrays(q, qd, qdd)
    return q, chain


def _differences(out: np.ndarray, first, second, third) -> List[np.ndarray]:
    """Joint rates (or accelerations) from the link rates: ``out[..., :] = (first, second - first, third -
    second)``; returns the three columns of ``out``."""
    columns = [out[..., k] for k in range(3)]
    columns[0][...] = first
    np.subtract(second, first, out=columns[1])
    np.subtract(third, second, out=columns[2])
    return columns


def inverse_motion(arm: Arm, tip_xz, tip_vel, tip_acc, phi, phid, phidd
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) from tip position/velocity/acceleration and bucket angle and its rates.

    qd = J^-1 [v; phid],  qdd = J^-1 ([a; phidd] - Jdot qd)  with J = d[x, z, phi]/dq (tip_jacobian);
    Jdot qd is the velocity-product part of eq. (17) (phi is linear in q, so its row is zero).
    """
    q, chain = inverse_motion_chain(arm, tip_xz, tip_vel, tip_acc, phi, phid, phidd)
    return q, stack_columns(chain.joint_rates, q.shape[:-1]), stack_columns(chain.joint_accels, q.shape[:-1])
