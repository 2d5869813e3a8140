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

The length is the same seen from the body of either end. Seen from the earlier body ``lo`` (base or boom),
that end is fixed and the other end P (on body ``hi``, the link the cylinder drives) moves with the links
lo+1..hi alone: P = O_lo+1 + sum_k g_k with the segments g_k = s_k (pin to pin) and, last, the lever R p of
the mount, turning at the relative link rates W_k = phid_k - phid_lo. With D = P - (the fixed end) (= +-d),

    dc/dq_j = (P - O_j) x D / c                  for the joints j = lo..hi-1 between the two bodies
    beta    = (|sum_k W_k g_k|^2 - sum_k W_k^2 D . g_k - cd^2) / c
            = (sum_k W_k^2 h_k + sum_{j<k} 2 W_j W_k g_j . g_k - cd^2) / c,     h_k = |g_k|^2 - D . g_k

(x the planar cross product; |g_k| is a link length or |p|). The rates are cd = J_c qd and the
accelerations cdd = J_c qdd + beta: the geometry (J_c, h_k, g_j . g_k) is computed once per configuration,
no point velocities or accelerations are needed.

Cylinder i drives joint i: one end is on link i, the other on a body before it, so c_i depends on
theta_i given the earlier angles. The inverse map is therefore closed form and sequential (boom, stick,
bucket): in the triangle pivot O_i - other mount - mount on link i, the law of cosines gives the angle at
the pivot, and the branch is the one on which dc_i/dtheta_i has the sign it has in the middle of the
joint ranges (no dead centre is crossed inside the workspace, checked in the tests).

Every formula works on a :class:`CylinderMap` over a ``kinematics.Chain``: d, c, the Jacobian rows and the
geometry of beta are computed once per configuration and shared (the pipeline reuses one map for the
lengths, rates, accelerations, the cylinder forces and the pin forces).

Single samples (q.shape == (3,)) or batches (..., 3); no Python loops over samples.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Tuple, Union

import numpy as np

from .arm import Arm
from .config import BODY_NAMES
from .kinematics import (Chain, Column, Pair, ReachError, check_finite, check_joint_limits, column_math,
                         matrix_vector, solve_lower_triangular, stack_columns, stack_matrix, wrap_joint, ZERO)

#: A cylinder end: (body index 0 base .. 3 bucket, (x, z) in that body's frame).
Mount = Tuple[int, Tuple[float, float]]


@dataclass(frozen=True)
class _Moving:
    """A cylinder seen from the body of its earlier end (module docstring): bodies ``lo`` < ``hi``, whether
    the moving end (on ``hi``) is the ``to`` end, the mounts (x, z) of the fixed and the moving end in their
    bodies' frames, |p|^2 of the moving one and the bodies between (whose segments lead to it)."""

    lo: int
    hi: int
    is_to: bool
    fixed_local: Tuple[float, float]
    moving_local: Tuple[float, float]
    radius_squared: float
    between: Tuple[int, ...]


@dataclass(frozen=True)
class _ArmCylinders:
    """What the cylinder maps need of an arm, read once per arm: mounts (from, to), inverse branches and each
    cylinder seen from its earlier body."""

    mounts: Tuple[Tuple[Mount, Mount], ...]
    senses: Tuple[float, float, float]
    moving: Tuple[_Moving, ...]


_PER_ARM: "weakref.WeakKeyDictionary[Arm, _ArmCylinders]" = weakref.WeakKeyDictionary()


def _mount(body: str, xz) -> Mount:
    return BODY_NAMES.index(body), (float(xz[0]), float(xz[1]))


def _per_arm(arm: Arm) -> _ArmCylinders:
    cached = _PER_ARM.get(arm)
    if cached is None:
        mounts = tuple((_mount(s.from_.body, s.from_.xz_m), _mount(s.to.body, s.to.xz_m)) for s in arm.cylinder_specs)
        moving = []
        for (body_from, local_from), (body_to, local_to) in mounts:
            (lo, fixed), (hi, moving_local) = sorted(((body_from, local_from), (body_to, local_to)))
            moving.append(_Moving(lo, hi, body_to > body_from, fixed, moving_local,
                                  moving_local[0] ** 2 + moving_local[1] ** 2, tuple(range(lo + 1, hi))))
        moving = tuple(moving)
        mid = 0.5 * (arm.joint_lower + arm.joint_upper)
        rows = CylinderMap(arm, Chain(arm, mid.tolist()), _ArmCylinders(mounts, (1.0, 1.0, 1.0), moving)
                           ).jacobian_rows()
        cached = _PER_ARM[arm] = _ArmCylinders(mounts, tuple(float(np.sign(rows[i][i])) for i in range(3)), moving)
    return cached


class CylinderMap:
    """The three cylinders on a :class:`kinematics.Chain`, each quantity computed once per configuration:
    d = P_to - P_from, the lengths c = |d| (eqs. 13-15), the rows of dc/dq (eqs. 20-22), the geometry of
    beta (module docstring) and, from the chain's motion (``Chain.set_motion``), the rates and
    accelerations. Columns as in ``kinematics``. The mounts' levers are not kept (``points`` computes the
    mount points again when asked)."""

    def __init__(self, arm: Arm, chain: Chain, per_arm: Optional[_ArmCylinders] = None):
        self.chain = chain
        per_arm = _per_arm(arm) if per_arm is None else per_arm
        self.mounts, self._moving = per_arm.mounts, per_arm.moving
        self.vector: List[Pair] = []
        self.moving_vector: List[Pair] = []          # D = P - (fixed end): d, or -d for a moving ``from`` end
        self.length: List[Column] = []
        self.inverse_length: List[Column] = []
        self._jacobian: List[List[Column]] = []
        self._segments: Optional[List[List[Pair]]] = []   # per cylinder: g_k (module docstring), until _geometry
        self._beta_geometry: Optional[List[Tuple[List[Column], List[Column]]]] = None
        self._points: Optional[List[Tuple[Pair, Pair]]] = None
        self._rates: Optional[Tuple[List[Column], List[Column]]] = None
        self._arrays: Optional[Tuple[List[Column], List[Column], np.ndarray, np.ndarray]] = None
        self._length_array: Optional[np.ndarray] = None
        for moving in self._moving:
            (dx, dz), lever = self._moving_vector(moving)
            length = chain.math.sqrt(dx * dx + dz * dz)
            inverse = 1.0 / length
            self.moving_vector.append((dx, dz))
            self.vector.append((dx, dz) if moving.is_to else (ZERO - dx, ZERO - dz))
            self.length.append(length)
            self.inverse_length.append(inverse)
            segments = [chain.segment[k] for k in moving.between]
            segments.append(lever)
            self._segments.append(segments)
            self._jacobian.append(self._jacobian_row(moving, dx, dz, inverse, segments))

    def _moving_vector(self, moving: _Moving) -> Tuple[Pair, Pair]:
        """D = P - (fixed end) = (O_hi - O_lo) - R p_fixed + R p_moving, and the moving mount's lever R p_moving.
        On the base (lo = 0) the origin is base_link's and the mount a constant: O_hi - p_fixed first."""
        chain, lo, hi = self.chain, moving.lo, moving.hi
        if lo == 0:
            (ox, oz), (fx, fz) = chain.origin[hi], moving.fixed_local
        else:
            if hi == lo + 1:
                ox, oz = chain.segment[lo]
            else:
                (hx, hz), (lx, lz) = chain.origin[hi], chain.origin[lo]
                ox, oz = hx - lx, hz - lz
            fx, fz = chain.lever(lo, moving.fixed_local, cache=False)
        rx, rz = chain.lever(hi, moving.moving_local, cache=False)
        return ((ox - fx) + rx, (oz - fz) + rz), (rx, rz)

    @staticmethod
    def _jacobian_row(moving: _Moving, dx: Column, dz: Column, inverse: Column, segments: List[Pair]) -> List[Column]:
        """dc/dq_j = (P - O_j) x D / c for j = lo..hi-1 (module docstring), ZERO for the other joints; P - O_j
        is the lever for the last joint and grows by one segment per joint before it."""
        row: List[Column] = [ZERO, ZERO, ZERO]
        ax, az = segments[-1]
        row[moving.hi - 1] = (ax * dz - az * dx) * inverse
        for j in range(moving.hi - 2, moving.lo - 1, -1):   # P - O_j+1 = (P - O_j+2) + s_j+1
            sx, sz = segments[j - moving.lo]
            ax, az = ax + sx, az + sz
            row[j] = (ax * dz - az * dx) * inverse
        return row

    def _geometry(self) -> List[Tuple[List[Column], List[Column]]]:
        """Per cylinder, h_k = |g_k|^2 - D . g_k per segment and 2 g_j . g_k per pair j < k (module docstring),
        computed on first use; the segments' levers are not kept beyond it."""
        if self._beta_geometry is None:
            self._beta_geometry = []
            for moving, (dx, dz), segments in zip(self._moving, self.moving_vector, self._segments):
                squares = [self.chain.lengths[k - 1] ** 2 for k in moving.between]
                h = [square - (dx * gx + dz * gz) for square, (gx, gz) in
                     zip(squares + [moving.radius_squared], segments)]
                pairs = [2.0 * (segments[j][0] * segments[k][0] + segments[j][1] * segments[k][1])
                         for k in range(len(segments)) for j in range(k)]
                self._beta_geometry.append((h, pairs))
            self._segments = None
        return self._beta_geometry

    @property
    def levers(self) -> List[Tuple[Optional[Pair], Optional[Pair]]]:
        """(R p_from, R p_to) per cylinder (None for a base mount), computed again on each call."""
        chain = self.chain
        return [tuple(chain.lever(body, local, cache=False) if body else None for body, local in ends)
                for ends in self.mounts]

    @property
    def points(self) -> List[Tuple[Pair, Pair]]:
        """(P_from, P_to) per cylinder in base_link (eq. 12), computed on first use."""
        if self._points is None:
            chain = self.chain
            self._points = [(chain.point(body_from, local_from, lever_from), chain.point(body_to, local_to, lever_to))
                            for ((body_from, local_from), (body_to, local_to)), (lever_from, lever_to)
                            in zip(self.mounts, self.levers)]
        return self._points

    def length_array(self) -> np.ndarray:
        """The lengths c as one array ``chain.shape + (3,)``, stacked once and shared by every caller (the
        length columns become views of it)."""
        if self._length_array is None:
            self._length_array = stack_columns(self.length, self.chain.shape)
            self.length = [self._length_array[..., k] for k in range(3)]
        return self._length_array

    def motion_arrays(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """c, cd, cdd as arrays ``shape + (3,)`` of a batch map whose chain carries its motion, stacked once
        per motion and shared (the rate columns become views of cd)."""
        chain = self.chain
        arrays = self._arrays
        if arrays is None or arrays[0] is not chain.joint_rates or arrays[1] is not chain.joint_accels:
            cd = stack_columns(self.rates(), chain.shape)
            self._rates = (chain.joint_rates, [cd[..., k] for k in range(3)])
            cdd = stack_columns(self.accelerations(), chain.shape)
            self._arrays = (chain.joint_rates, chain.joint_accels, cd, cdd)
        return self.length_array(), self._arrays[2], self._arrays[3]

    def moving_end(self, i: int) -> Tuple[_Moving, Pair]:
        """Cylinder i seen from the body of its earlier end (module docstring): that description and D."""
        return self._moving[i], self.moving_vector[i]

    def jacobian_rows(self) -> List[List[Column]]:
        """dc_i/dq_j = (P - O_j) x D / c for the joints between the bodies of the two ends (module docstring;
        eqs. 20-22), ZERO for the others: a joint that turns both ends, or neither, leaves c unchanged."""
        return self._jacobian

    def rates(self) -> List[Column]:
        """cd = J_c qd (eqs. 20-22), computed once per motion of the chain."""
        rates = self.chain.joint_rates              # set_motion replaces this list: the cache follows it
        if self._rates is None or self._rates[0] is not rates:
            self._rates = (rates, matrix_vector(self.jacobian_rows(), rates))
        return self._rates[1]

    def accelerations(self) -> List[Column]:
        """cdd = J_c qdd + beta(q, qd), beta of the relative motion of the moving end (module docstring)."""
        chain = self.chain
        joint_rates, joint_accels = chain.joint_rates, chain.joint_accels
        out = []
        for moving, row, cd, inv, (h, pairs) in zip(self._moving, self._jacobian, self.rates(), self.inverse_length,
                                                    self._geometry()):
            relative = [joint_rates[moving.lo]]      # W_k = phid_k - phid_lo: sums of the joint rates between
            for k in moving.between:
                relative.append(relative[-1] + joint_rates[k])
            product = ZERO
            for k, (w, h_k) in enumerate(zip(relative, h)):
                square = chain.rate_squared[moving.lo + k + 1] if moving.lo == 0 else w * w
                product = product + square * h_k
            pair = iter(pairs)
            for k in range(len(relative)):
                for j in range(k):
                    product = product + relative[j] * relative[k] * next(pair)
            out.append(row[0] * joint_accels[0] + row[1] * joint_accels[1] + row[2] * joint_accels[2]
                       + (product - cd * cd) * inv)
        return out


def _map(arm: Arm, q, qd=None, qdd=None, with_motion: bool = False) -> CylinderMap:
    chain = Chain(arm, np.asarray(q, dtype=np.float64))
    if with_motion:
        chain.set_motion(np.asarray(qd, dtype=np.float64), None if qdd is None else np.asarray(qdd, dtype=np.float64))
    return CylinderMap(arm, chain)


def _shape(*arrays) -> Tuple[int, ...]:
    return np.broadcast_shapes(*(np.shape(a)[:-1] for a in arrays if a is not None))


def mount_points(arm: Arm, q: np.ndarray) -> Dict[str, Tuple[np.ndarray, np.ndarray]]:
    """Cylinder name -> (P_from, P_to), each (..., 2) in base_link (for drawing and for checks)."""
    cylinders = _map(arm, q)
    shape = cylinders.chain.shape
    return {name: tuple(stack_columns(p, shape) for p in ends) for name, ends in zip(arm.cylinder_names,
                                                                                  cylinders.points)}


def lengths(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Pin-to-pin cylinder lengths c (..., 3), eqs. (13)-(15) corrected."""
    cylinders = _map(arm, q)
    return stack_columns(cylinders.length, cylinders.chain.shape)


def jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """J_c = dc/dq (..., 3, 3), row i = cylinder i (eqs. 20-22 corrected; lower triangular here)."""
    cylinders = _map(arm, q)
    return stack_matrix(cylinders.jacobian_rows(), cylinders.chain.shape)


def rates(arm: Arm, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Extension rates cd = J_c(q) qd (..., 3)."""
    return stack_columns(_map(arm, q, qd, with_motion=True).rates(), _shape(q, qd))


def accelerations(arm: Arm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Extension accelerations cdd = J_c qdd + beta(q, qd) (..., 3), second-order term included."""
    return stack_columns(_map(arm, q, qd, qdd, with_motion=True).accelerations(), _shape(q, qd, qdd))


def bias(arm: Arm, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """beta(q, qd) = cdd at qdd = 0 (the velocity-product term), (..., 3)."""
    return stack_columns(_map(arm, q, qd, with_motion=True).accelerations(), _shape(q, qd))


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
    return np.array(_per_arm(arm).senses)


def _solve_joint(arm: Arm, i: int, chain: Chain, c_i: Column, sense: float) -> Tuple[Column, Column]:
    """theta_i from c_i given the chain up to link i (law of cosines at pivot O_i); also the cosine
    (|.| <= 1 valid)."""
    (body_from, local_from), (body_to, local_to) = _per_arm(arm).mounts[i]
    other_body, other_local, local = ((body_from, local_from, local_to) if body_to == i + 1
                                      else (body_to, local_to, local_from))
    pivot_x, pivot_z = chain.origin[i + 1]
    other_x, other_z = chain.point(other_body, other_local)
    ux, uz = other_x - pivot_x, other_z - pivot_z
    geometry = column_math(ux)                       # plain floats for the boom: both points are fixed
    d = geometry.sqrt(ux * ux + uz * uz)
    r = math.hypot(*local)
    cosine = (r * r + d * d - c_i * c_i) / (2.0 * d * r)
    angle = column_math(cosine)
    clipped = np.clip(cosine, -1.0, 1.0) if angle is np else min(max(cosine, -1.0), 1.0)
    theta = geometry.arctan2(uz, ux) + sense * angle.arccos(clipped) - math.atan2(local[1], local[0])
    if i:
        theta = theta - chain.angle[i]
    return theta, cosine


def solve_lengths(arm: Arm, c: np.ndarray, cd: Optional[np.ndarray] = None, cdd: Optional[np.ndarray] = None
                  ) -> Tuple[np.ndarray, CylinderMap]:
    """q (..., 3) from cylinder lengths and the CylinderMap at q, whose chain carries qd = J_c^-1 cd and
    qdd = J_c^-1 (cdd - beta(q, qd)) when the rates are given (see :func:`joints_from_lengths`)."""
    c = np.asarray(c, dtype=np.float64)
    describe = _describe_lengths(c.reshape(-1, 3), arm.cylinder_names)
    given_rates = {name: np.broadcast_to(np.asarray(v, dtype=np.float64), c.shape).reshape(-1, 3)
                   for name, v in (("cd", cd), ("cdd", cdd)) if v is not None}
    check_finite(describe, c=c.reshape(-1, 3), **given_rates)
    stroke_check(arm, c)
    if cd is None and cdd is not None:
        raise ValueError("joints_from_lengths: cdd given without cd")
    sense = _per_arm(arm).senses
    chain = Chain(arm)
    for i in range(3):
        theta, cosine = _solve_joint(arm, i, chain, c[..., i], sense[i])
        broken = np.abs(cosine).reshape(-1) > 1.0
        if broken.any():
            index = int(np.flatnonzero(broken)[0])
            name = arm.cylinder_names[i]
            raise ReachError(index, "no assembly", f"{describe(index)}: {name} cannot close its triangle "
                             f"with the pins at these lengths", name, float(c.reshape(-1, 3)[index, i]))
        chain.add_link(wrap_joint(arm, i, theta))
    q = stack_columns(chain.theta, c.shape[:-1])
    check_joint_limits(arm, q, describe)
    cylinders = CylinderMap(arm, chain)
    if cd is not None:                               # J_c is lower triangular: forward substitution
        rows = cylinders.jacobian_rows()
        cd = np.broadcast_to(np.asarray(cd, dtype=np.float64), q.shape)
        qd = solve_lower_triangular(rows, [cd[..., k] for k in range(3)])
        qdd = None
        if cdd is not None:
            chain.set_motion(qd)
            beta = cylinders.accelerations()
            cdd = np.broadcast_to(np.asarray(cdd, dtype=np.float64), q.shape)
            qdd = solve_lower_triangular(rows, [cdd[..., k] - beta[k] for k in range(3)])
        chain.set_motion(qd, qdd)
    return q, cylinders


def joints_from_lengths(arm: Arm, c: np.ndarray, cd: Optional[np.ndarray] = None,
                        cdd: Optional[np.ndarray] = None
                        ) -> Union[np.ndarray, Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]]:
    """Joint angles from cylinder lengths (closed form, boom -> stick -> bucket); with rates, also motion.

    Returns q (..., 3) when only ``c`` is given, else (q, qd, qdd) with qd = J_c^-1 cd and
    qdd = J_c^-1 (cdd - beta(q, qd)) (qdd is None without ``cdd``). ReachError for the first sample
    outside a stroke ("stroke"), that cannot be assembled ("no assembly") or outside the joint limits,
    or whose c, cd or cdd holds a NaN or inf ("not finite").
    """
    q, cylinders = solve_lengths(arm, c, cd, cdd)
    if cd is None:
        return q
    chain = cylinders.chain
    qdd = None if cdd is None else stack_columns(chain.joint_accels, q.shape[:-1])
    return q, stack_columns(chain.joint_rates, q.shape[:-1]), qdd


__all__ = ["CylinderMap", "mount_points", "lengths", "jacobian", "rates", "accelerations", "bias",
           "stroke_limits", "stroke_fraction", "stroke_check", "senses", "solve_lengths", "joints_from_lengths"]
