"""The paper's three simulation conditions (section 2, "Simulation"), each a plain function.

(a) ``force``: cylinder forces and a digging load are applied and the time response is measured: forward
    dynamics ``pinocchio.aba`` under ``tau = J_c^T F`` (``dynamics.forward_dynamics``: the cylinders' end
    forces enter as ``fext``, which is ``J_c^T F`` by virtual work) integrated by the classical fixed-step
    Runge-Kutta 4 method; the integration step is independent of the output rate
    (each output interval is split into equal steps no longer than ``dt``). Outputs joint and cylinder
    displacement, velocity and acceleration.
(b) ``displacement``: a bucket-tip trajectory is prescribed; inverse kinematics (``kinematics.inverse_motion``,
    eqs. 7-12, 16-17) gives joint angles, rates, accelerations, and eqs. (13)-(15) the cylinder displacements,
    rates and accelerations.
(c) ``mixed``: cylinder extensions and the resistive force are prescribed; ``cylinders.joints_from_lengths``
    gives the joint motion, inverse dynamics (``dynamics.inverse_dynamics``, vectorised Kane by default,
    Pinocchio RNEA as reference) the cylinder forces and pin forces, and eqs. (5)-(6) the power and energy.

Loads. A load is anything with ``force_xz`` (N, 2) (on the bucket at its tip, base_link) and
``payload_mass`` (N,) - a ``TipLoad`` or a ``soil.SoilLoad``. The force condition takes instead a load
*function* ``load_fn(t, q, qd) -> (tip_force (2,), payload_mass)`` evaluated at every Runge-Kutta stage;
if it also has ``commit(t, q, qd)`` that is called once per accepted step (``SoilCoupledLoad``: the muck
pile remembers what has been cut). ``prescribed_load`` turns a time series into such a function.
"""
from __future__ import annotations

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
    """The mixed condition: the motion plus loads, torques tau (N, 3), cylinder forces (N, 3) N, chamber
    pressures (N, 3) Pa, pin wrenches {"A","B","C"} -> (N, 6), power per cylinder (N, 3) W (eq. 5), total
    power (N,) W (eq. 6), energy per cylinder (N, 3) J and total energy (N,) J since t[0]."""

    tip_force: np.ndarray
    payload_mass: np.ndarray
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


def _motion(arm, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> dict[str, np.ndarray]:
    """JointMotion fields from the joint motion (cylinder quantities by eqs. 13-15)."""
    return dict(t=t, q=q, qd=qd, qdd=qdd, c=cylinders.lengths(arm, q), cd=cylinders.rates(arm, q, qd),
                cdd=cylinders.accelerations(arm, q, qd, qdd))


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
def displacement(arm, tip_path) -> JointMotion:
    """Condition (b): joint and cylinder motion that make the tip follow ``tip_path`` (a
    ``trajectories.TipPath`` or a ``TipMotion``: anything with t, xz, phi and ``derivatives()``).

    ReachError for the first sample out of reach, outside a joint limit or outside a cylinder stroke.
    """
    vel, acc, phid, phidd = tip_path.derivatives()
    q, qd, qdd = kinematics.inverse_motion(arm, tip_path.xz, vel, acc, tip_path.phi, phid, phidd)
    motion = _motion(arm, np.asarray(tip_path.t, dtype=float), q, qd, qdd)
    cylinders.stroke_check(arm, motion["c"])
    return JointMotion(**motion)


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


def mixed(arm, t, c, cd, cdd, load: Load | None = None, backend: str = "vectorized") -> MixedResult:
    """Condition (c): cylinder extensions c, rates cd, accelerations cdd (N, 3) and a tip load -> cylinder
    forces, pin forces, pressures, power and energy. ``backend``: "vectorized" (Kane, whole trajectory at
    once) or "pinocchio" (RNEA per sample, the reference). ReachError for a sample outside a stroke."""
    t = _times(t)
    q, qd, qdd = cylinders.joints_from_lengths(arm, c, cd, cdd)
    tip_force, payload_mass = _load_arrays(load, t.size)
    ne = dynamics.inverse_dynamics(arm, q, qd, qdd, tip_force, payload_mass, backend=backend)
    cd = np.asarray(cd, dtype=float)
    cylinder_power = dynamics.power(ne.cylinder_force, cd)
    cylinder_energy = dynamics.energy(t, cylinder_power)
    return MixedResult(t=t, q=q, qd=qd, qdd=qdd, c=np.asarray(c, dtype=float), cd=cd,
                       cdd=np.asarray(cdd, dtype=float), tip_force=tip_force, payload_mass=payload_mass,
                       tau=ne.tau, cylinder_force=ne.cylinder_force,
                       chamber_pressure=dynamics.chamber_pressures(arm, ne.cylinder_force), pin_force=ne.pin_force,
                       power=cylinder_power, total_power=dynamics.total_power(cylinder_power),
                       cylinder_energy=cylinder_energy, energy=cylinder_energy.sum(axis=-1))


# ------------------------------------------------------------------------------------------ (a) force
def _interpolator(t: np.ndarray, values: np.ndarray, name: str) -> Callable[[float], np.ndarray]:
    """Piecewise-linear interpolation of ``values`` (N, ...) sampled at ``t`` (held beyond the ends)."""
    values = np.asarray(values, dtype=float)
    if values.shape[0] != t.size:
        raise ValueError(f"{name} has {values.shape[0]} samples: must have {t.size} to match t")
    flat = values.reshape(t.size, -1)

    def at(time: float) -> np.ndarray:
        return np.array([np.interp(time, t, column) for column in flat.T]).reshape(values.shape[1:])
    return at


def prescribed_load(t, load: Load) -> LoadFunction:
    """A load function for ``force`` from a load time series (linear interpolation in time)."""
    t = _times(t)
    force_at = _interpolator(t, load.force_xz, "load.force_xz")
    mass_at = _interpolator(t, load.payload_mass, "load.payload_mass")
    return lambda time, q, qd: (force_at(time), float(mass_at(time)))


class SoilCoupledLoad:
    """Eq. (4) driven by the simulated tip (``soil.SoilState``): a load function for ``force``.

    Stage evaluations (``__call__``) see the committed cut history; ``commit`` adds an accepted state. The
    first stage of a step is the state just committed, whose load ``commit`` keeps.
    """

    def __init__(self, arm, soil_set: str | None = None):
        self.arm = arm
        self.state = SoilState(arm.cfg, soil_set)
        self._committed: tuple[float, np.ndarray, np.ndarray, tuple[np.ndarray, float]] | None = None

    def _tip(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        return kinematics.tip_position(self.arm, q), kinematics.tip_velocity(self.arm, q, qd), float(np.sum(q))

    @staticmethod
    def _as_load(load) -> tuple[np.ndarray, float]:
        return load.force_xz[0], float(load.payload_mass[0])

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, float]:
        if self._committed is not None:
            time, position, velocity, load = self._committed
            if time == t and np.array_equal(position, q) and np.array_equal(velocity, qd):
                return load
        return self._as_load(self.state.peek(t, *self._tip(q, qd)))

    def commit(self, t: float, q: np.ndarray, qd: np.ndarray) -> None:
        load = self._as_load(self.state.step(t, *self._tip(q, qd)))
        self._committed = (t, np.array(q, dtype=float), np.array(qd, dtype=float), load)


def _no_load(time: float, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, float]:
    return np.zeros(2), 0.0


def force(arm, t, cylinder_force, q0, qd0, load_fn: LoadFunction | None = None, dt: float | None = None
          ) -> ForceResult:
    """Condition (a): integrate the arm from ``q0, qd0`` at ``t[0]`` under ``cylinder_force`` and report at
    the times ``t`` (N,).

    ``cylinder_force``: (N, 3) samples at ``t`` (linearly interpolated between them) or a callable
    ``F(time) -> (3,)``. ``load_fn``: see the module docstring (None: no load). ``dt``: the largest RK4 step
    (default: the smallest output interval).
    """
    t = _times(t)
    force_at = cylinder_force if callable(cylinder_force) else _interpolator(t, cylinder_force, "cylinder_force")
    load_fn = _no_load if load_fn is None else load_fn
    commit = getattr(load_fn, "commit", None)
    step_max = float(np.min(np.diff(t))) if dt is None and t.size > 1 else dt
    if t.size > 1 and not (step_max is not None and math.isfinite(step_max) and step_max > 0.0):
        raise ValueError(f"dt = {dt}: must be a finite number of seconds > 0")

    def acceleration(time: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        tip, payload = load_fn(time, q, qd)
        return dynamics.forward_dynamics(arm, q, qd, force_at(time), tip, payload)

    q = np.empty((t.size, 3))
    qd = np.empty((t.size, 3))
    tip_force = np.empty((t.size, 2))
    payload_mass = np.empty(t.size)
    q[0], qd[0] = np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float)
    if commit:
        commit(t[0], q[0], qd[0])
    tip_force[0], payload_mass[0] = load_fn(t[0], q[0], qd[0])
    for k in range(t.size - 1):
        steps = max(1, math.ceil((t[k + 1] - t[k]) / step_max - 1e-9))
        times = np.linspace(t[k], t[k + 1], steps + 1)
        position, velocity = q[k], qd[k]
        for start, end in zip(times[:-1], times[1:]):
            position, velocity = _rk4_step(acceleration, start, position, velocity, end - start)
            if commit:
                commit(end, position, velocity)
        q[k + 1], qd[k + 1] = position, velocity
        tip_force[k + 1], payload_mass[k + 1] = load_fn(t[k + 1], position, velocity)

    applied = np.array([force_at(time) for time in t]).reshape(t.size, 3)
    qdd = dynamics.forward_dynamics(arm, q, qd, applied, tip_force, payload_mass)
    return ForceResult(**_motion(arm, t, q, qd, qdd), cylinder_force=applied, tip_force=tip_force,
                       payload_mass=payload_mass)


def _rk4_step(acceleration: Callable, time: float, q: np.ndarray, qd: np.ndarray, h: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """One classical Runge-Kutta 4 step of ``q' = qd, qd' = acceleration(t, q, qd)``."""
    k1q, k1v = qd, acceleration(time, q, qd)
    k2q, k2v = qd + 0.5 * h * k1v, acceleration(time + 0.5 * h, q + 0.5 * h * k1q, qd + 0.5 * h * k1v)
    k3q, k3v = qd + 0.5 * h * k2v, acceleration(time + 0.5 * h, q + 0.5 * h * k2q, qd + 0.5 * h * k2v)
    k4q, k4v = qd + h * k3v, acceleration(time + h, q + h * k3q, qd + h * k3v)
    return (q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q),
            qd + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
