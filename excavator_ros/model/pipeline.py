"""The offline dig: tip path -> displacement condition -> soil load -> mixed condition, in one vectorised call.

:func:`run_dig` is what ``excavator dig`` computes through the ROS graph, without ROS:

1. the tip path: a paper path of section 3.1 (:func:`trajectories.paper_path`) or a user path;
2. condition (b), displacement (:func:`conditions.displacement`): inverse kinematics (eqs. 7-12, 16-17) and
   the cylinder maps (eqs. 13-15, 20-22) -> ``q, qd, qdd, c, cd, cdd``;
3. the digging load of the commanded tip path against the muck pile (:func:`soil.resistance`, eq. 4), and
   the weight of the material cut so far;
4. condition (c), mixed (:func:`conditions.mixed`): joints from the cylinder lengths, inverse dynamics
   (eqs. 1-3), cylinder forces, chamber pressures, pin forces A/B/C, power (eqs. 5-6) and energy.

Every step works on the whole run at once (no Python loop over samples). Pass an :class:`Arm` rather than
a config when running many digs: the Arm (URDF, Pinocchio model and data) is then built once.

:func:`mixed_from_cylinders` is what the simulator node does with a received ``cylinder_trajectory``: joints
from the lengths, the tip path by forward kinematics, the soil load of that tip path, the mixed condition.

``condition="force"`` runs condition (a) open loop: the cylinder forces the mixed condition needs for the
path drive the forward dynamics (:func:`conditions.force`, RK4, soil load coupled to the simulated tip);
the achieved motion is then evaluated like a received cylinder trajectory and ``drift_m`` is how far the tip
ended up from the commanded path.

Loads reported: ``digging_force_xz`` is the eq. (4) resistance acting on the bucket at the tip;
``bucket_load_xz`` adds the weight of the material held, ``[0, -m g]`` (the topic table's bucket_load).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from excavator_ros.model import analysis, conditions, cylinders, kinematics, soil, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import ExcavatorConfig
from excavator_ros.model.trajectories import PathError, TipPath

CONDITIONS = ("mixed", "force")


@dataclass(frozen=True, eq=False)
class DigResult(conditions.MixedResult):
    """Every time series of a dig at the samples ``t`` (N,), SI units, base_link axes: the mixed condition's
    (:class:`conditions.MixedResult`: motion, tip, torques, cylinder forces, pressures, pins, power, energy;
    its ``tip_force`` is the eq. (4) digging force, also named ``digging_force_xz``) plus the dig's inputs and
    loads.

    ``tip_commanded_xz`` is the commanded tip at ``t`` (None when no path was given), ``commanded`` the
    commanded path itself. ``bucket_load_xz`` adds the material weight to the digging force. ``drift_m``
    (force condition): achieved - commanded tip distance at the end.
    """

    cfg: ExcavatorConfig
    profile: str
    condition: str
    duration_s: float
    tip_commanded_xz: np.ndarray | None
    commanded: TipPath | None
    bucket_load_xz: np.ndarray
    cut_volume: np.ndarray
    soil_load: soil.SoilLoad
    drift_m: float | None = None

    @property
    def digging_force_xz(self) -> np.ndarray:
        """The eq. (4) resistance on the bucket at the tip (N, 2): the mixed condition's tip force."""
        return self.tip_force

    def to_series(self) -> analysis.RunSeries:
        """The run as an :class:`analysis.RunSeries` (what a bag of the same run gives)."""
        return analysis.RunSeries(
            t=self.t, joint_position=self.q, joint_velocity=self.qd, joint_effort=self.tau,
            cylinder_length=self.c, cylinder_rate=self.cd, cylinder_force=self.cylinder_force, power=self.power,
            tip_xz=self.tip_xz,
            commanded_t=None if self.commanded is None else self.commanded.t,
            commanded_tip_xz=None if self.commanded is None else self.commanded.xz,
            digging_force_xz=self.digging_force_xz, bucket_load_xz=self.bucket_load_xz, pin_force=self.pin_force,
            profile=self.profile, duration_s=self.duration_s, condition=self.condition)

    def summary(self) -> dict[str, Any]:
        """The summary.json metrics (:func:`analysis.summarize`)."""
        return analysis.summarize(self.to_series(), self.cfg)


def _arm(cfg_or_arm: ExcavatorConfig | Arm) -> Arm:
    return cfg_or_arm if isinstance(cfg_or_arm, Arm) else Arm.from_config(cfg_or_arm)


def dig_path(cfg: ExcavatorConfig, profile: str = "medium", duration: float | None = None,
             path: TipPath | str | os.PathLike | None = None, rate_hz: float | None = None) -> TipPath:
    """The commanded tip path of a dig: the paper path ``profile``, or ``path`` (a TipPath or a path file)
    resampled at ``rate_hz`` when given. A ``duration`` that contradicts the user path is refused; every
    path is bounded by digging.max_duration_s and digging.max_samples (trajectories.sample_times)."""
    if path is None:
        return trajectories.paper_path(cfg, profile, duration, rate_hz)
    if isinstance(path, TipPath):
        tip_path = path
        trajectories.check_limits(cfg, tip_path, f"path {tip_path.name!r}")
    else:
        tip_path = trajectories.load_path_file(path, cfg)
    if duration is not None and not np.isclose(duration, tip_path.duration, rtol=1e-9, atol=0.0):
        raise PathError(f"duration = {duration}: the path {tip_path.name!r} lasts {tip_path.duration} s")
    return tip_path if rate_hz is None else tip_path.resample(rate_hz, cfg)


def _commanded_at(commanded: TipPath, t: np.ndarray) -> np.ndarray:
    """The commanded tip at the times t: its own samples when t are its times, else its spline (clamped)."""
    if np.array_equal(t, commanded.t):
        return commanded.xz
    return trajectories.spline(commanded.t, commanded.xz)(np.clip(t, commanded.t[0], commanded.t[-1]))


def _result(arm: Arm, mixed: conditions.MixedResult, load: soil.SoilLoad, commanded: TipPath | None,
            profile: str, condition: str, drift_m: float | None = None) -> DigResult:
    """A DigResult from the mixed condition and the soil load it used."""
    bucket_load = load.force_xz.copy()              # the digging force plus the weight [0, -m g]
    bucket_load[:, 1] -= arm.cfg.gravity_m_s2 * load.payload_mass
    tip_commanded = None if commanded is None else _commanded_at(commanded, mixed.t)
    duration = commanded.duration if commanded is not None else float(mixed.t[-1] - mixed.t[0])
    return DigResult(**{f.name: getattr(mixed, f.name) for f in fields(mixed)},
                     cfg=arm.cfg, profile=profile, condition=condition, duration_s=duration,
                     tip_commanded_xz=tip_commanded, commanded=commanded, bucket_load_xz=bucket_load,
                     cut_volume=load.cut_volume, soil_load=load, drift_m=drift_m)


def mixed_from_cylinders(arm: Arm, t, c, cd, cdd, *, commanded: TipPath | None = None, profile: str = "custom",
                         condition: str = "mixed") -> DigResult:
    """The mixed condition of a cylinder trajectory (what the simulator does with ``cylinder_trajectory``):
    joints from lengths -> tip path (forward kinematics) -> soil load (eq. 4) -> forces, pins, power.

    ``commanded``: the commanded tip path, if known (for the tip error). ReachError outside a stroke.
    """
    q, cylinder_map = cylinders.solve_lengths(arm, c, cd, cdd)
    chain, shape = cylinder_map.chain, q.shape[:-1]
    tip = kinematics.tip_local(arm)
    load = soil.resistance(arm.cfg, t, kinematics.stack_columns(chain.point(3, tip), shape),
                           kinematics.stack_columns(chain.point_velocity(3, tip), shape), chain.angle[3])
    mixed = conditions.mixed(arm, t, c, cd, cdd, load, cylinder_map=cylinder_map)
    return _result(arm, mixed, load, commanded, profile, condition)


def run_dig(cfg_or_arm: ExcavatorConfig | Arm, profile: str = "medium", duration: float | None = None,
            path: TipPath | str | os.PathLike | None = None, rate_hz: float | None = None,
            condition: str = "mixed") -> DigResult:
    """One dig without ROS: path -> displacement -> soil -> mixed (module docstring).

    ``profile`` deep | medium | shallow (ignored when ``path`` is given: the result is named after the
    path); ``duration`` default digging.standard_duration_s; ``rate_hz`` default digging.sample_rate_hz for
    paper paths, the path's own samples for user paths; ``condition`` "mixed" or "force".
    PathError / ReachError / ValueError name the bad input.
    """
    if condition not in CONDITIONS:
        raise ValueError(f"condition = {condition!r}: unknown: choose one of {', '.join(CONDITIONS)}")
    arm = _arm(cfg_or_arm)
    commanded = dig_path(arm.cfg, profile, duration, path, rate_hz)
    load, step = _path_dynamics(arm, commanded)
    result = _result(arm, conditions.mixed_outputs(arm, step), load, commanded, commanded.name, "mixed")
    return result if condition == "mixed" else _run_force(arm, result)


def _path_dynamics(arm: Arm, commanded: TipPath) -> tuple[soil.SoilLoad, conditions.MixedDynamics]:
    """Displacement, soil load and the mixed condition's dynamics of a commanded path, on the displacement's
    CylinderMap (``conditions.mixed_dynamics``). The map and its chain live in this scope only: their
    columns are freed before the mixed condition's outputs are allocated."""
    motion, cylinder_map = conditions.displacement_map(arm, commanded)
    chain = cylinder_map.chain                       # its bucket angle is phi: cos and sin computed once
    load = soil.resistance(arm.cfg, commanded.t, commanded.xz, commanded.derivatives().vel, commanded.phi,
                           phi_cos_sin=(chain.cos[3], chain.sin[3]))
    return load, conditions.mixed_dynamics(arm, motion.t, motion.c, motion.cd, motion.cdd, load,
                                           cylinder_map=cylinder_map)


def _run_force(arm: Arm, reference: DigResult) -> DigResult:
    """Condition (a) open loop with the cylinder forces of the mixed ``reference`` run of the same path."""
    forced = conditions.force(arm, reference.t, reference.cylinder_force, reference.q[0], reference.qd[0],
                              conditions.SoilCoupledLoad(arm))
    result = mixed_from_cylinders(arm, forced.t, forced.c, forced.cd, forced.cdd, commanded=reference.commanded,
                                  profile=reference.profile, condition="force")
    return replace(result, drift_m=float(np.linalg.norm(result.tip_xz[-1] - result.tip_commanded_xz[-1])))
