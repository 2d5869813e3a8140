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

Every formula works on a :class:`CylinderMap` over a ``kinematics.Chain``: mount points, d, c and the
Jacobian rows are computed once per configuration and shared (the pipeline reuses one map for the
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
from .kinematics import (Chain, Column, Pair, ReachError, Solver3, check_finite, check_joint_limits, column_math,
                         stack_columns, stack_matrix, wrap_joint, ZERO)

#: A cylinder end: (body index 0 base .. 3 bucket, (x, z) in that body's frame).
Mount = Tuple[int, Tuple[float, float]]


@dataclass(frozen=True)
class _ArmCylinders:
    """What the cylinder maps need of an arm, read once per arm: mounts (from, to) and inverse branches."""

    mounts: Tuple[Tuple[Mount, Mount], ...]
    senses: Tuple[float, float, float]
    turning: Tuple[Tuple[Tuple[int, bool], ...], ...]      # per cylinder: (joint, turns the ``to`` end?)


_PER_ARM: "weakref.WeakKeyDictionary[Arm, _ArmCylinders]" = weakref.WeakKeyDictionary()


def _mount(body: str, xz) -> Mount:
    return BODY_NAMES.index(body), (float(xz[0]), float(xz[1]))


def _per_arm(arm: Arm) -> _ArmCylinders:
    cached = _PER_ARM.get(arm)
    if cached is None:
        mounts = tuple((_mount(s.from_.body, s.from_.xz_m), _mount(s.to.body, s.to.xz_m)) for s in arm.cylinder_specs)
        # joint j turns body j+1 and the bodies after it: it changes c only if it turns exactly one end
        turning = tuple(tuple((j, body_to > j) for j in range(3) if (body_from > j) != (body_to > j))
                        for (body_from, _), (body_to, _) in mounts)
        mid = 0.5 * (arm.joint_lower + arm.joint_upper)
        rows = CylinderMap(arm, Chain(arm, mid.tolist()), _ArmCylinders(mounts, (1.0, 1.0, 1.0), turning)
                           ).jacobian_rows()
        cached = _PER_ARM[arm] = _ArmCylinders(mounts, tuple(float(np.sign(rows[i][i])) for i in range(3)), turning)
    return cached


class CylinderMap:
    """The three cylinders on a :class:`kinematics.Chain`, each quantity computed once: the mount points,
    d = P_to - P_from, the lengths c = |d| (eqs. 13-15), the rows of dc/dq (eqs. 20-22) and, from the
    chain's motion (``Chain.set_motion``), the rates and accelerations. Columns as in ``kinematics``."""

    def __init__(self, arm: Arm, chain: Chain, per_arm: Optional[_ArmCylinders] = None):
        self.chain = chain
        per_arm = _per_arm(arm) if per_arm is None else per_arm
        self.mounts, self._turning = per_arm.mounts, per_arm.turning
        self.levers: List[Tuple[Pair, Pair]] = []
        self.points: List[Tuple[Pair, Pair]] = []
        self.vector: List[Pair] = []
        self.length: List[Column] = []
        self.inverse_length: List[Column] = []
        self._jacobian: Optional[List[List[Column]]] = None
        self._velocities: Optional[Tuple[List[Column], List[Pair]]] = None
        self._length_array: Optional[np.ndarray] = None
        for (body_from, local_from), (body_to, local_to) in self.mounts:
            levers = chain.lever(body_from, local_from) if body_from else None, chain.lever(body_to, local_to)
            p_from, p_to = chain.point(body_from, local_from, levers[0]), chain.point(body_to, local_to, levers[1])
            dx, dz = p_to[0] - p_from[0], p_to[1] - p_from[1]
            length = chain.math.sqrt(dx * dx + dz * dz)
            self.levers.append(levers)
            self.points.append((p_from, p_to))
            self.vector.append((dx, dz))
            self.length.append(length)
            self.inverse_length.append(1.0 / length)

    def length_array(self) -> np.ndarray:
        """The lengths c as one array ``chain.shape + (3,)``, stacked once and shared by every caller."""
        if self._length_array is None:
            self._length_array = stack_columns(self.length, self.chain.shape)
        return self._length_array

    def jacobian_rows(self) -> List[List[Column]]:
        """dc_i/dq_j = d . (dP_to/dq_j - dP_from/dq_j) / c. A joint that turns both ends (or neither) leaves
        c unchanged: ZERO; one that turns one end P about its pin O gives +-(P - O) x d / c (eqs. 20-22;
        x the planar cross product), + for the ``to`` end."""
        if self._jacobian is None:
            rows = []
            origin = self.chain.origin
            for turning, (p_from, p_to), (dx, dz), inv in zip(self._turning, self.points, self.vector,
                                                              self.inverse_length):
                row: List[Column] = [ZERO, ZERO, ZERO]
                for j, turns_to in turning:
                    (px, pz), (ox, oz) = (p_to if turns_to else p_from), origin[j + 1]
                    moment = ((px - ox) * dz - (pz - oz) * dx) * inv
                    row[j] = moment if turns_to else -moment
                rows.append(row)
            self._jacobian = rows
        return self._jacobian

    def _relative(self, of: Callable[..., Pair]) -> List[Pair]:
        """of(P_to) - of(P_from) per cylinder (velocities or accelerations of the ends, Chain methods)."""
        out = []
        for ((body_from, local_from), (body_to, local_to)), (lever_from, lever_to) in zip(self.mounts, self.levers):
            (fx, fz), (tx, tz) = of(body_from, local_from, lever_from), of(body_to, local_to, lever_to)
            out.append((tx - fx, tz - fz))
        return out

    def _end_velocities(self) -> List[Pair]:
        """d(d)/dt per cylinder, computed once per motion of the chain."""
        rates = self.chain.joint_rates              # set_motion replaces this list: the cache follows it
        if self._velocities is None or self._velocities[0] is not rates:
            self._velocities = (rates, self._relative(self.chain.point_velocity))
        return self._velocities[1]

    def rates(self) -> List[Column]:
        """cd = d . dd / c with dd = d(d)/dt (= J_c qd)."""
        return [(dx * vx + dz * vz) * inv
                for (dx, dz), (vx, vz), inv in zip(self.vector, self._end_velocities(), self.inverse_length)]

    def accelerations(self) -> List[Column]:
        """cdd = (|dd|^2 + d . ddd) / c - (d . dd)^2 / c^3 (= J_c qdd + beta(q, qd))."""
        out = []
        for (dx, dz), (vx, vz), (ax, az), inv in zip(self.vector, self._end_velocities(),
                                                     self._relative(self.chain.point_acceleration),
                                                     self.inverse_length):
            along = (dx * vx + dz * vz) * inv                                 # d . dd / c
            out.append((vx * vx + vz * vz + dx * ax + dz * az - along * along) * inv)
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
    if cd is not None:
        jacobian = Solver3(cylinders.jacobian_rows())
        cd = np.broadcast_to(np.asarray(cd, dtype=np.float64), q.shape)
        qd = jacobian.solve([cd[..., k] for k in range(3)])
        qdd = None
        if cdd is not None:
            chain.set_motion(qd)
            beta = cylinders.accelerations()
            cdd = np.broadcast_to(np.asarray(cdd, dtype=np.float64), q.shape)
            qdd = jacobian.solve([cdd[..., k] - beta[k] for k in range(3)])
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
