"""The paper's three simulation conditions (section 2, "Simulation"), each a plain function.

(a) ``force``: cylinder forces and a digging load are applied and the time response is measured: forward
    dynamics ``pinocchio.aba`` under ``tau = J_c^T F + J_tip^T F_tip + J_p^T W`` (virtual work,
    ``dynamics.forward_dynamics_sample``) integrated by the classical fixed-step Runge-Kutta 4 method; the
    integration step is independent of the output rate (each output interval is split into equal steps no
    longer than ``dt``). Outputs joint and cylinder displacement, velocity and acceleration. The stepper runs
    on plain Python floats (a scalar ``kinematics.Chain``, ``math``, one ``aba`` call per stage), since an
    ODE is sequential and numpy's per-call overhead would dominate single samples.
(b) ``displacement``: a bucket-tip trajectory is prescribed; inverse kinematics (``kinematics.inverse_motion``,
    eqs. 7-12, 16-17) gives joint angles, rates, accelerations, and eqs. (13)-(15) the cylinder displacements,
    rates and accelerations.
(c) ``mixed``: cylinder extensions and the resistive force are prescribed; ``cylinders.joints_from_lengths``
    gives the joint motion, inverse dynamics (``dynamics.inverse_dynamics``, vectorised Newton-Euler by default,
    Pinocchio RNEA as reference) the cylinder forces and pin forces, and eqs. (5)-(6) the power and energy.

Loads. A load is anything with ``force_xz`` (N, 2) (on the bucket at its tip, base_link) and
``payload_mass`` (N,) - a ``TipLoad`` or a ``soil.SoilLoad``. The force condition takes instead a load
*function* ``load_fn(t, q, qd) -> (tip_force (2,), payload_mass)`` evaluated at every Runge-Kutta stage;
if it also has ``commit(t, q, qd)`` that is called once per accepted step (``SoilCoupledLoad``: the muck
pile remembers what has been cut). ``prescribed_load`` turns a time series into such a function. The load
functions of this module also have the plain-float form ``at(t, chain, qd) -> ((Fx, Fz), payload_mass)``
(and ``commit_at(t, chain, qd)``) on the stepper's scalar Chain at q and the rates qd (three floats), which
the stepper uses when present.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from excavator_ros.model import cylinders, dynamics, kinematics
from excavator_ros.model.soil import SoilState


class Load(Protocol):
    """A tip load along a trajectory (``TipLoad``, ``soil.SoilLoad``)."""

    force_xz: np.ndarray
    payload_mass: np.ndarray


LoadFunction = Callable[[float, np.ndarray, np.ndarray], tuple[np.ndarray, float]]


@dataclass(frozen=True)
class TipLoad:
    """A prescribed tip load: force (N, 2) on the bucket at its tip (base_link), payload mass (N,) kg."""

    force_xz: np.ndarray
    payload_mass: np.ndarray


@dataclass(frozen=True)
class TipMotion:
    """A bucket-tip trajectory given as arrays: t (N,), xz / vel / acc (N, 2), phi / phid / phidd (N,)."""

    t: np.ndarray
    xz: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    phi: np.ndarray
    phid: np.ndarray
    phidd: np.ndarray

    def derivatives(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(vel, acc, phid, phidd), as ``trajectories.TipPath.derivatives``."""
        return self.vel, self.acc, self.phid, self.phidd


@dataclass(frozen=True)
class JointMotion:
    """Joint and cylinder motion at times t (N,): q, qd, qdd (N, 3) rad; c, cd, cdd (N, 3) m."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    c: np.ndarray
    cd: np.ndarray
    cdd: np.ndarray


@dataclass(frozen=True)
class MixedResult(JointMotion):
    """The mixed condition: the motion plus loads, the bucket tip (N, 2) by forward kinematics (eq. 12),
    torques tau (N, 3), cylinder forces (N, 3) N, chamber
    pressures (N, 3) Pa, pin wrenches {"A","B","C"} -> (N, 6), power per cylinder (N, 3) W (eq. 5), total
    power (N,) W (eq. 6), energy per cylinder (N, 3) J and total energy (N,) J since t[0]."""

    tip_force: np.ndarray
    payload_mass: np.ndarray
    tip_xz: np.ndarray
    tau: np.ndarray
    cylinder_force: np.ndarray
    chamber_pressure: np.ndarray
    pin_force: dict[str, np.ndarray]
    power: np.ndarray
    total_power: np.ndarray
    cylinder_energy: np.ndarray
    energy: np.ndarray


@dataclass(frozen=True)
class ForceResult(JointMotion):
    """The force condition: the motion plus the applied cylinder forces (N, 3) and loads at the outputs."""

    cylinder_force: np.ndarray
    tip_force: np.ndarray
    payload_mass: np.ndarray


def _motion(t: np.ndarray, cylinder_map: cylinders.CylinderMap) -> dict[str, np.ndarray]:
    """JointMotion fields from the CylinderMap at q whose chain carries qd, qdd (eqs. 13-15, 20-22)."""
    q, qd, qdd = cylinder_map.chain.motion_arrays()
    c, cd, cdd = cylinder_map.motion_arrays()
    return dict(t=t, q=q, qd=qd, qdd=qdd, c=c, cd=cd, cdd=cdd)


def _motion_of(arm, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> dict[str, np.ndarray]:
    """JointMotion fields from a joint motion (N, 3) arrays."""
    chain = kinematics.Chain(arm, q).set_motion(qd, qdd)
    return _motion(t, cylinders.CylinderMap(arm, chain))


def _times(t) -> np.ndarray:
    """Strictly increasing finite times (N,), N >= 1; ValueError naming the first bad sample."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t has shape {t.shape}: must be a non-empty 1-D array of times")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"t[{bad[0]}] = {t[bad[0]]}: must be finite")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        raise ValueError(f"t[{bad[0] + 1}] = {t[bad[0] + 1]}: must be greater than t[{bad[0]}] = {t[bad[0]]}")
    return t


# ----------------------------------------------------------------------------------- (b) displacement
def displacement_map(arm, tip_path) -> tuple[JointMotion, cylinders.CylinderMap]:
    """:func:`displacement` and the CylinderMap it was computed on (its chain carries qd, qdd), which
    :func:`mixed` can reuse for the same motion."""
    vel, acc, phid, phidd = tip_path.derivatives()
    _, chain = kinematics.inverse_motion_chain(arm, tip_path.xz, vel, acc, tip_path.phi, phid, phidd)
    cylinder_map = cylinders.CylinderMap(arm, chain)
    motion = JointMotion(**_motion(np.asarray(tip_path.t, dtype=float), cylinder_map))
    cylinders.stroke_check(arm, motion.c)
    return motion, cylinder_map


def displacement(arm, tip_path) -> JointMotion:
    """Condition (b): joint and cylinder motion that make the tip follow ``tip_path`` (a
    ``trajectories.TipPath`` or a ``TipMotion``: anything with t, xz, phi and ``derivatives()``).

    ReachError for the first sample out of reach, outside a joint limit or outside a cylinder stroke.
    """
    return displacement_map(arm, tip_path)[0]


# ------------------------------------------------------------------------------------------ (c) mixed
def _load_arrays(load: Load | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Tip force (n, 2) and payload mass (n,) of a load (zeros for None); ValueError on a shape mismatch."""
    if load is None:
        return np.zeros((n, 2)), np.zeros(n)
    force = np.asarray(load.force_xz, dtype=float)
    mass = np.asarray(load.payload_mass, dtype=float)
    if force.shape != (n, 2) or mass.shape != (n,):
        raise ValueError(f"load has force_xz {force.shape} and payload_mass {mass.shape}: must be ({n}, 2) "
                         f"and ({n},) to match t")
    return force, mass


#: How far (m) the lengths of a given CylinderMap may be from the c handed to ``mixed`` (round-off only).
MAP_LENGTH_TOLERANCE_M = 1e-9


def _given_map(cylinder_map: cylinders.CylinderMap, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, qd, qdd of a CylinderMap handed to ``mixed``; ValueError if its lengths are not ``c`` (``c`` may be
    the map's own length array, as in ``displacement_map``'s motion: then there is nothing to compare)."""
    chain = cylinder_map.chain
    if chain.joint_accels is None:
        raise ValueError("cylinder_map: its chain has no motion (Chain.set_motion with qd and qdd)")
    lengths = cylinder_map.length_array()
    if lengths is not c and (lengths.shape != c.shape
                             or np.max(np.abs(lengths - c), initial=0.0) > MAP_LENGTH_TOLERANCE_M):
        raise ValueError("cylinder_map: its cylinder lengths are not c (a map of another motion)")
    return chain.motion_arrays()


def mixed(arm, t, c, cd, cdd, load: Load | None = None, backend: str = "vectorized",
          cylinder_map: cylinders.CylinderMap | None = None) -> MixedResult:
    """Condition (c): cylinder extensions c, rates cd, accelerations cdd (N, 3) and a tip load -> cylinder
    forces, pin forces, pressures, power and energy. ``backend``: "vectorized" (Newton-Euler, whole trajectory at
    once) or "pinocchio" (RNEA per sample, the reference). ReachError for a sample outside a stroke.

    ``cylinder_map``: the CylinderMap of the joint motion of these extensions when the caller already has it
    (``displacement_map``, ``cylinders.solve_lengths``), so the inverse map is not solved again.

    The two steps, :func:`mixed_dynamics` then :func:`mixed_outputs`."""
    return mixed_outputs(arm, mixed_dynamics(arm, t, c, cd, cdd, load, backend, cylinder_map))


@dataclass(frozen=True)
class MixedDynamics(JointMotion):
    """The mixed condition up to its dynamics (:func:`mixed_dynamics`): the motion, the loads, the tip (N, 2)
    and the inverse dynamics (torques, cylinder forces, pins)."""

    tip_force: np.ndarray
    payload_mass: np.ndarray
    tip_xz: np.ndarray
    ne: dynamics.NEResult


def mixed_dynamics(arm, t, c, cd, cdd, load: Load | None = None, backend: str = "vectorized",
                   cylinder_map: cylinders.CylinderMap | None = None) -> MixedDynamics:
    """The step of :func:`mixed` that needs the joint motion (its Chain and CylinderMap): joints from the
    lengths (unless ``cylinder_map`` is given), inverse dynamics, cylinder and pin forces, the tip by forward
    kinematics (eq. 12). A caller that holds no other reference to the map frees its columns before
    :func:`mixed_outputs` allocates the rest (``pipeline.run_dig``: fewer fresh pages)."""
    t = _times(t)
    c = np.asarray(c, dtype=float)
    if cylinder_map is None:
        q, cylinder_map = cylinders.solve_lengths(arm, c, cd, cdd)
        chain = cylinder_map.chain
        qd, qdd = (kinematics.stack_columns(columns, q.shape[:-1]) for columns in (chain.joint_rates,
                                                                                 chain.joint_accels))
    else:
        q, qd, qdd = _given_map(cylinder_map, c)
    tip_force, payload_mass = _load_arrays(load, t.size)
    ne = dynamics.inverse_dynamics_on(arm, cylinder_map, tip_force, payload_mass, backend=backend)
    tip_xz = kinematics.point_array(cylinder_map.chain, 3, kinematics.tip_local(arm))
    return MixedDynamics(t=t, q=q, qd=qd, qdd=qdd, c=c, cd=np.asarray(cd, dtype=float),
                         cdd=np.asarray(cdd, dtype=float), tip_force=tip_force, payload_mass=payload_mass,
                         tip_xz=tip_xz, ne=ne)


def mixed_outputs(arm, step: MixedDynamics) -> MixedResult:
    """The step of :func:`mixed` after the dynamics: chamber pressures, power per cylinder (eq. 5) and in
    total (eq. 6), energy per cylinder and in total since t[0]."""
    ne = step.ne
    cylinder_power = dynamics.power(ne.cylinder_force, step.cd)
    cylinder_energy = dynamics.energy(step.t, cylinder_power)
    return MixedResult(t=step.t, q=step.q, qd=step.qd, qdd=step.qdd, c=step.c, cd=step.cd, cdd=step.cdd,
                       tip_force=step.tip_force, payload_mass=step.payload_mass, tip_xz=step.tip_xz,
                       tau=ne.tau, cylinder_force=ne.cylinder_force,
                       chamber_pressure=dynamics.chamber_pressures(arm, ne.cylinder_force), pin_force=ne.pin_force,
                       power=cylinder_power, total_power=dynamics.total_power(cylinder_power),
                       cylinder_energy=cylinder_energy, energy=dynamics.total_power(cylinder_energy))


# ------------------------------------------------------------------------------------------ (a) force
ScalarForce = Callable[[float], list]


def piecewise_linear(t, values, name: str = "values") -> Callable[[float], list]:
    """Linear interpolation of ``values`` (N, ...) sampled at increasing times ``t`` (N,), held beyond the
    ends, as a function time -> list of floats (np.interp's rule, evaluated with plain floats)."""
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    if values.shape[0] != t.size:
        raise ValueError(f"{name} has {values.shape[0]} samples: must have {t.size} to match t")
    times = t.tolist()
    rows = values.reshape(t.size, -1).tolist()
    slopes = [[(b - a) / (t1 - t0) for a, b in zip(r0, r1)]
              for t0, t1, r0, r1 in zip(times[:-1], times[1:], rows[:-1], rows[1:])]
    last = len(times) - 1

    def at(time: float) -> list:
        if time >= times[last]:
            return list(rows[last])
        if time <= times[0]:
            return list(rows[0])
        j = bisect.bisect_right(times, time) - 1
        if time == times[j]:
            return list(rows[j])
        offset = time - times[j]
        return [slope * offset + value for slope, value in zip(slopes[j], rows[j])]
    return at


class _ArrayLoad:
    """The plain-float form (``at``, ``commit_at``) of a user load function ``(t, q, qd) -> (tip, m)``."""

    def __init__(self, load_fn: LoadFunction):
        self.load_fn = load_fn
        self._commit = getattr(load_fn, "commit", None)

    def at(self, time: float, chain: kinematics.Chain, qd: list) -> tuple[tuple[float, float], float]:
        tip, mass = self.load_fn(time, np.array(chain.theta), np.array(qd))
        tip = np.asarray(tip, dtype=float).reshape(2)
        return (float(tip[0]), float(tip[1])), float(mass)

    def commit_at(self, time: float, chain: kinematics.Chain, qd: list) -> None:
        if self._commit is not None:
            self._commit(time, np.array(chain.theta), np.array(qd))


class _ScalarLoadFunction:
    """A load function whose work is :meth:`at` on a scalar Chain; calling it with arrays builds that Chain."""

    arm: object

    def at(self, time: float, chain: kinematics.Chain, qd: list) -> tuple[tuple[float, float], float]:
        raise NotImplementedError

    def _chain(self, q) -> kinematics.Chain:
        return kinematics.Chain(self.arm, np.asarray(q, dtype=float).reshape(3).tolist())

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, float]:
        tip, mass = self.at(float(t), self._chain(q), np.asarray(qd, dtype=float).reshape(3).tolist())
        return np.array(tip), mass


class PrescribedLoad:
    """A load time series as a load function for ``force`` (linear interpolation in time, any q, qd)."""

    def __init__(self, t, load: Load):
        t = _times(t)
        self._force_at = piecewise_linear(t, load.force_xz, "load.force_xz")
        self._mass_at = piecewise_linear(t, load.payload_mass, "load.payload_mass")

    def at(self, time: float, chain: kinematics.Chain | None = None, qd: list | None = None
           ) -> tuple[tuple[float, float], float]:
        fx, fz = self._force_at(time)
        return (fx, fz), self._mass_at(time)[0]

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, float]:
        tip, mass = self.at(float(t))
        return np.array(tip), mass


def prescribed_load(t, load: Load) -> PrescribedLoad:
    """A load function for ``force`` from a load time series (linear interpolation in time)."""
    return PrescribedLoad(t, load)


class SoilCoupledLoad(_ScalarLoadFunction):
    """Eq. (4) driven by the simulated tip (``soil.SoilState``): a load function for ``force``.

    Stage evaluations (``__call__`` / ``at``) see the committed cut history; ``commit`` adds an accepted
    state. The first stage of a step is the state just committed, whose load ``commit`` keeps.
    """

    def __init__(self, arm, soil_set: str | None = None):
        self.arm = arm
        self.state = SoilState(arm.cfg, soil_set)
        self._tip = kinematics.tip_local(arm)
        self._committed: tuple[float, list, list, tuple[tuple[float, float], float]] | None = None

    def _load(self, chain: kinematics.Chain, commit: bool) -> tuple[tuple[float, float], float]:
        x, z = chain.point(3, self._tip)
        return self.state.load_at(x, z, chain.angle[3], commit)

    def at(self, time: float, chain: kinematics.Chain, qd: list) -> tuple[tuple[float, float], float]:
        if self._committed is not None:
            when, position, velocity, load = self._committed
            if when == time and position == chain.theta and velocity == qd:
                return load
        return self._load(chain, commit=False)

    def commit_at(self, time: float, chain: kinematics.Chain, qd: list) -> None:
        load = self._load(chain, commit=True)
        self._committed = (time, list(chain.theta), list(qd), load)

    def commit(self, t: float, q: np.ndarray, qd: np.ndarray) -> None:
        self.commit_at(float(t), self._chain(q), np.asarray(qd, dtype=float).reshape(3).tolist())


class _NoLoad:
    def at(self, time: float, chain: kinematics.Chain, qd: list) -> tuple[tuple[float, float], float]:
        return (0.0, 0.0), 0.0


def _scalar_load(load_fn: LoadFunction | None):
    if load_fn is None:
        return _NoLoad()
    return load_fn if hasattr(load_fn, "at") else _ArrayLoad(load_fn)


def _scalar_force(cylinder_force, t: np.ndarray) -> ScalarForce:
    if not callable(cylinder_force):
        return piecewise_linear(t, cylinder_force, "cylinder_force")

    def at(time: float) -> list:
        return np.asarray(cylinder_force(time), dtype=float).reshape(3).tolist()
    return at


class _Stepper:
    """RK4 on plain floats: q, qd lists of 3; one scalar Chain, CylinderMap and ``aba`` per stage."""

    def __init__(self, arm, force_at: ScalarForce, load):
        self.arm, self.force_at, self.load = arm, force_at, load
        self._committed: tuple[list, kinematics.Chain] | None = None
        self.commit_load = getattr(load, "commit_at", None)

    def chain(self, q: list) -> kinematics.Chain:
        """The scalar Chain at q (the one built at the last commit when q is that state)."""
        if self._committed is not None and self._committed[0] is q:
            return self._committed[1]
        return kinematics.Chain(self.arm, q)

    def acceleration(self, time: float, q: list, qd: list) -> list:
        chain = self.chain(q)
        tip, payload = self.load.at(time, chain, qd)
        return dynamics.forward_dynamics_sample(self.arm, cylinders.CylinderMap(self.arm, chain), qd,
                                                self.force_at(time), tip, payload)

    def step(self, time: float, q: list, qd: list, h: float) -> tuple[list, list]:
        """One classical Runge-Kutta 4 step of ``q' = qd, qd' = acceleration(t, q, qd)``."""
        half = 0.5 * h
        k1v = self.acceleration(time, q, qd)
        k2q = [v + half * a for v, a in zip(qd, k1v)]
        k2v = self.acceleration(time + half, [p + half * v for p, v in zip(q, qd)], k2q)
        k3q = [v + half * a for v, a in zip(qd, k2v)]
        k3v = self.acceleration(time + half, [p + half * v for p, v in zip(q, k2q)], k3q)
        k4q = [v + h * a for v, a in zip(qd, k3v)]
        k4v = self.acceleration(time + h, [p + h * v for p, v in zip(q, k3q)], k4q)
        sixth = h / 6.0
        return ([p + sixth * (a + 2.0 * b + 2.0 * c + d) for p, a, b, c, d in zip(q, qd, k2q, k3q, k4q)],
                [v + sixth * (a + 2.0 * b + 2.0 * c + d) for v, a, b, c, d in zip(qd, k1v, k2v, k3v, k4v)])

    def commit(self, time: float, q: list, qd: list) -> None:
        self._committed = (q, kinematics.Chain(self.arm, q))
        if self.commit_load is not None:
            self.commit_load(time, self._committed[1], qd)


def force(arm, t, cylinder_force, q0, qd0, load_fn: LoadFunction | None = None, dt: float | None = None
          ) -> ForceResult:
    """Condition (a): integrate the arm from ``q0, qd0`` at ``t[0]`` under ``cylinder_force`` and report at
    the times ``t`` (N,).

    ``cylinder_force``: (N, 3) samples at ``t`` (linearly interpolated between them) or a callable
    ``F(time) -> (3,)``. ``load_fn``: see the module docstring (None: no load). ``dt``: the largest RK4 step
    (default: the smallest output interval). ValueError if the state stops being finite.
    """
    t = _times(t)
    force_at = _scalar_force(cylinder_force, t)
    load = _scalar_load(load_fn)
    step_max = float(np.min(np.diff(t))) if dt is None and t.size > 1 else dt
    if t.size > 1 and not (step_max is not None and math.isfinite(step_max) and step_max > 0.0):
        raise ValueError(f"dt = {dt}: must be a finite number of seconds > 0")
    stepper = _Stepper(arm, force_at, load)

    times = t.tolist()
    position = np.asarray(q0, dtype=float).reshape(3).tolist()
    velocity = np.asarray(qd0, dtype=float).reshape(3).tolist()
    states = [(position, velocity)]
    stepper.commit(times[0], position, velocity)
    loads = [load.at(times[0], stepper.chain(position), velocity)]
    for k in range(t.size - 1):
        steps = max(1, math.ceil((times[k + 1] - times[k]) / step_max - 1e-9))
        edges = np.linspace(times[k], times[k + 1], steps + 1).tolist()
        for start, end in zip(edges[:-1], edges[1:]):
            position, velocity = stepper.step(start, position, velocity, end - start)
            stepper.commit(end, position, velocity)
        if not all(map(math.isfinite, position + velocity)):
            raise ValueError(f"force condition: the state at t = {times[k + 1]} s is not finite "
                             f"(q = {position}, qd = {velocity})")
        states.append((position, velocity))
        loads.append(load.at(times[k + 1], stepper.chain(position), velocity))

    q = np.array([s[0] for s in states])
    qd = np.array([s[1] for s in states])
    tip_force = np.array([tip for tip, _ in loads])
    payload_mass = np.array([mass for _, mass in loads])
    applied = np.array([force_at(time) for time in times]).reshape(t.size, 3)
    qdd = dynamics.forward_dynamics(arm, q, qd, applied, tip_force, payload_mass)
    return ForceResult(**_motion_of(arm, t, q, qd, qdd), cylinder_force=applied, tip_force=tip_force,
                       payload_mass=payload_mass)
