"""Digging resistance of the muck pile: Alekseeva's eq. (4), its direction, and the material held.

Eq. (4) (Alekseeva et al. 1985, as printed in the paper)::

    F_r = k_p [ k_s b h  +  mu N  +  eps (1 + V_s / V_b) b h sum_i dx_i ]
              `cutting'   `friction'  `filling'

* ``h``: current cut thickness = depth of the tip beneath the muck-pile face, normal to the face
  (``trajectories.depth_beneath_face``; 0 outside the pile). The tip is *in the pile* when ``h > 0``, i.e.
  more than ``muck_pile.contact_tolerance_m`` (1e-9 m) behind the face, so contact (and with it the
  friction term) does not depend on round-off for a tip that lies on the face.
* ``V_s``: volume cut so far = ``b`` x the area between the face and the tip path travelled so far
  (``trajectories.cut_area``, a trapezoid of ``h ds`` along the face). Material already cut stays cut:
  ``V_s`` is the running maximum of that area times ``b``, so it never decreases (a path that backs
  along the face and advances again does not count the same strip twice).
* ``sum_i dx_i``: cumulative horizontal travel ``|dx|`` of the tip over the path segments that touch the
  pile (at least one end with ``h > 0``).
* ``V_b``: bucket capacity, ``b``: bucket width (config ``bucket``); ``k_p, k_s, mu, N, eps``: the active
  soil set (config ``soil``; Table 2 by default). Units: ``k_s`` Pa, ``N`` N, ``eps`` N/m^3, so every term
  is in N. Outside the pile ``F_r = 0`` (no contact, so no friction term either).

Direction (Figure 3). The bucket bottom plane has the angle ``beta = phi + theta_b`` from base_link x
(``phi = theta1 + theta2 + theta3``, ``theta_b`` = config ``bucket.bottom_angle_rad``); the bucket advances
along it. ``F_r`` acts on the bucket at the tip *against* that direction::

    force_xz = -F_r [cos beta, sin beta] = -F_t e_t - F_n e_n

with the path tangent ``e_t = [cos th_dg, sin th_dg]`` (digging angle ``th_dg`` = angle of the tip
velocity against the horizontal), the path normal ``e_n = [-sin th_dg, cos th_dg]`` (``e_t`` turned by +90
deg, toward +z when digging forward) and so ``F_t = F_r cos(beta - th_dg)`` (tangential resistance, > 0
opposing the motion when the bucket advances along its bottom), ``F_n = F_r sin(beta - th_dg)``. When the
tip is at rest ``th_dg`` is taken as ``beta`` (all resistance tangential).

The material held, ``m = rho V_s`` (config ``material.density_kg_m3``), is a weight at
``bucket.payload_centroid_xz_m`` in the bucket frame (applied by ``dynamics``).

Magnitude. Table 2 taken literally in SI (``k_s = 5.5 Pa``, ``eps = 55 N/m^3``) gives a resistance of only
hundreds of newtons for the paper's paths (the filling term dominates), tiny next to the arm's weight of
about 1 MN; config ``soil.sets.table2_kilo`` reads the table in kilo-units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from excavator_ros.model.trajectories import FaceFrame, area_along_face


@dataclass(frozen=True)
class SoilLoad:
    """Eq. (4) along a path: every array has the path's leading shape ``(N,)`` (force ``(N, 2)``).

    ``force_xz`` acts on the bucket at its tip, base_link [x, z] (N). ``cutting``, ``friction``, ``filling``
    are the three terms of eq. (4) each multiplied by ``k_p``, so ``resistance = cutting + friction +
    filling``. ``tangential`` / ``normal`` are ``F_t`` / ``F_n`` (module docstring).
    """

    t: np.ndarray
    force_xz: np.ndarray
    resistance: np.ndarray
    tangential: np.ndarray
    normal: np.ndarray
    digging_angle: np.ndarray
    bottom_angle: np.ndarray
    depth: np.ndarray
    cut_volume: np.ndarray
    horizontal_travel: np.ndarray
    payload_mass: np.ndarray
    cutting: np.ndarray
    friction: np.ndarray
    filling: np.ndarray


class _History(NamedTuple):
    """What eq. (4) remembers between samples: the last sample and the cumulative quantities."""

    xz: tuple[float, float]     # last tip point
    depth: float                # its depth beneath the face
    area: float                 # signed cut area so far (trajectories.cut_area)
    cut_volume: float           # V_s so far (never decreasing)
    horizontal_travel: float    # sum |dx| inside the pile so far


def _soil_set(cfg, soil_set: str | None):
    """The named soil set (default: config soil.active); ValueError naming the set when unknown."""
    name = cfg.soil.active if soil_set is None else soil_set
    if name not in cfg.soil.sets:
        raise ValueError(f"soil set {name!r}: unknown: choose one of {', '.join(cfg.soil.sets)}")
    return cfg.soil.sets[name]


def _accumulate(cfg, tip_xz: np.ndarray, history: _History | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Depth h, signed cut area, cut volume V_s and horizontal travel at the samples ``tip_xz`` (N, 2)
    following ``history`` (None: the first sample starts the path, nothing cut yet)."""
    if history is None:
        return _accumulate_path(cfg, tip_xz)
    face = FaceFrame.from_config(cfg)
    first = np.array(history.xz)
    points = np.concatenate((first[None, :], tip_xz), axis=0)
    s, d = face.coordinates(points[:, 0], points[:, 1])
    depth_at_points = face.depth(points[:, 1], d)    # the last sample of the history first
    depth = depth_at_points[1:]                      # = trajectories.depth_beneath_face(cfg, tip_xz)
    depths = np.concatenate(([history.depth], depth))
    area = history.area + area_along_face(s, depth_at_points)[1:]     # = trajectories.cut_area(cfg, points)
    touches = (depths[1:] > 0.0) | (depths[:-1] > 0.0)
    travel = history.horizontal_travel + np.cumsum(np.where(touches, np.abs(np.diff(points[:, 0])), 0.0))
    volume = np.maximum(history.cut_volume, cfg.bucket.width_m * np.maximum.accumulate(area))
    return depth, area, volume, travel


def _accumulate_path(cfg, tip_xz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_accumulate` of a path from its start (no history): the area and the travel start at 0 and
    sum the strips between consecutive samples; while no strip is negative (the tip never backs along the
    face) the running maximum of the area is the area itself."""
    face = FaceFrame.from_config(cfg)
    x, z = tip_xz[:, 0], tip_xz[:, 1]
    s, d = face.coordinates(x, z)
    depth = face.depth(z, d)                         # = trajectories.depth_beneath_face(cfg, tip_xz)
    n = depth.shape[0]
    strips = 0.5 * (depth[1:] + depth[:-1]) * np.diff(s)
    area = np.empty(n)                               # = trajectories.cut_area(cfg, tip_xz)
    area[:1] = 0.0
    np.cumsum(strips, out=area[1:])
    inside = depth > 0.0
    touches = inside[1:] | inside[:-1]
    travel = np.empty(n)
    travel[:1] = 0.0
    np.cumsum(np.where(touches, np.abs(np.diff(x)), 0.0), out=travel[1:])
    cut = area if (strips >= 0.0).all() else np.maximum.accumulate(area)
    return depth, area, cfg.bucket.width_m * cut, travel


def _terms(cfg, soil, depth, volume, travel):
    """The cutting, friction and filling terms of eq. (4) (each times k_p) from the depth h, the cut volume
    V_s and the horizontal travel: columns (arrays, or plain floats for one sample)."""
    width = cfg.bucket.width_m
    cutting = soil.k_p * soil.k_s_Pa * width * depth
    contact = soil.k_p * soil.mu * soil.N_N
    friction = (contact if depth > 0.0 else 0.0) if isinstance(depth, float) else np.where(depth > 0.0, contact, 0.0)
    filling = soil.k_p * soil.epsilon_N_m3 * (1.0 + volume / cfg.bucket.capacity_m3) * width * depth * travel
    return cutting, friction, filling


def _eq4(cfg, soil, t, tip_vel, phi, depth, volume, travel, phi_cos_sin=None) -> SoilLoad:
    """Eq. (4), its direction and the payload, from the per-sample state (all arrays of shape (N,));
    ``phi_cos_sin``: cos and sin of phi when the caller has them.

    The direction needs no further trigonometry: e(beta) follows from e(phi) and the constant bottom angle
    by the angle-addition formulas, and cos, sin of beta - th_dg from e(th_dg) = v / |v|."""
    cutting, friction, filling = _terms(cfg, soil, depth, volume, travel)
    resistance = cutting + friction + filling
    theta_b = cfg.bucket.bottom_angle_rad
    bottom = np.asarray(phi, dtype=float) + theta_b
    if phi_cos_sin is None:
        cos_bottom, sin_bottom = np.cos(bottom), np.sin(bottom)
    else:
        cos_phi, sin_phi = phi_cos_sin
        cos_b, sin_b = math.cos(theta_b), math.sin(theta_b)
        cos_bottom, sin_bottom = cos_phi * cos_b - sin_phi * sin_b, sin_phi * cos_b + cos_phi * sin_b
    vx, vz = tip_vel[:, 0], tip_vel[:, 1]
    speed_squared = vx * vx + vz * vz
    moving = speed_squared > 0.0
    at_rest = not moving.all()
    digging = np.where(moving, np.arctan2(vz, vx), bottom) if at_rest else np.arctan2(vz, vx)
    speed = np.sqrt(speed_squared)
    inverse_speed = np.divide(1.0, speed, out=np.zeros_like(speed), where=moving) if at_rest else 1.0 / speed
    along_x, along_z = vx * inverse_speed, vz * inverse_speed          # e(th_dg); 0 at rest
    cos_relative = cos_bottom * along_x + sin_bottom * along_z          # cos(beta - th_dg)
    sin_relative = sin_bottom * along_x - cos_bottom * along_z          # sin(beta - th_dg)
    if at_rest:
        cos_relative[~moving] = 1.0                                    # th_dg = beta (sin is 0 there)
    force = np.empty(resistance.shape + (2,))
    against = -resistance
    np.multiply(against, cos_bottom, out=force[:, 0])
    np.multiply(against, sin_bottom, out=force[:, 1])
    return SoilLoad(t=t, force_xz=force, resistance=resistance,
                    tangential=resistance * cos_relative, normal=resistance * sin_relative,
                    digging_angle=digging, bottom_angle=bottom, depth=depth, cut_volume=volume,
                    horizontal_travel=travel, payload_mass=cfg.material.density_kg_m3 * volume,
                    cutting=cutting, friction=friction, filling=filling)


def _as_samples(t, tip_xz, tip_vel, phi) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Float arrays t (N,), tip_xz (N, 2), tip_vel (N, 2), phi (N,); ValueError naming a bad input."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    tip_xz = np.asarray(tip_xz, dtype=float).reshape(-1, 2)
    tip_vel = np.asarray(tip_vel, dtype=float).reshape(-1, 2)
    phi = np.atleast_1d(np.asarray(phi, dtype=float))
    n = t.shape[0]
    for name, value, shape in (("tip_xz", tip_xz, (n, 2)), ("tip_vel", tip_vel, (n, 2)), ("phi", phi, (n,))):
        if value.shape != shape:
            raise ValueError(f"{name} has shape {value.shape}: must be {shape} to match t")
        if np.isfinite(value).all():
            continue
        bad = np.flatnonzero(~np.isfinite(value.reshape(n, -1)).all(axis=1))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] = {value[bad[0]]}: must be finite")
    return t, tip_xz, tip_vel, phi


def resistance(cfg, t, tip_xz, tip_vel, phi, soil_set: str | None = None, phi_cos_sin=None) -> SoilLoad:
    """Eq. (4) along a whole tip path at once: times ``t`` (N,), tip points ``tip_xz`` (N, 2) and
    velocities ``tip_vel`` (N, 2) in base_link, bucket angle ``phi`` (N,). The first sample starts the
    path (nothing cut yet). ``soil_set`` names a config soil set (default ``soil.active``);
    ``phi_cos_sin``: (cos phi, sin phi) (N,) each, when the caller has them (the inverse kinematics)."""
    t, tip_xz, tip_vel, phi = _as_samples(t, tip_xz, tip_vel, phi)
    depth, _, volume, travel = _accumulate(cfg, tip_xz, None)
    return _eq4(cfg, _soil_set(cfg, soil_set), t, tip_vel, phi, depth, volume, travel, phi_cos_sin)


class SoilState:
    """Eq. (4) step by step (the force condition): the same rules as ``resistance`` on one sample at a time.

    ``peek`` evaluates a candidate sample without remembering it (Runge-Kutta stages); ``step`` evaluates
    and commits it. A path fed sample by sample through ``step`` gives exactly ``resistance`` of the path.
    ``load_at`` is the plain-float fast path of both (force and payload only, no arrays).
    """

    def __init__(self, cfg, soil_set: str | None = None):
        self.cfg = cfg
        self.soil = _soil_set(cfg, soil_set)
        self.face = FaceFrame.from_config(cfg)
        self.history: _History | None = None

    def _advance(self, x: float, z: float) -> _History:
        """The history after the tip point (x, z): the trapezoid strip of cut area, V_s = b max(area), the
        horizontal travel while touching the pile (the one-sample form of ``_accumulate``)."""
        s, d = self.face.coordinates(x, z)
        depth = self.face.depth(z, d)
        last = self.history
        if last is None:
            return _History(xz=(x, z), depth=depth, area=0.0, cut_volume=0.0, horizontal_travel=0.0)
        s_last, _ = self.face.coordinates(*last.xz)
        area = last.area + 0.5 * (depth + last.depth) * (s - s_last)
        touches = depth > 0.0 or last.depth > 0.0
        travel = last.horizontal_travel + (abs(x - last.xz[0]) if touches else 0.0)
        volume = max(last.cut_volume, self.cfg.bucket.width_m * area)
        return _History(xz=(x, z), depth=depth, area=area, cut_volume=volume, horizontal_travel=travel)

    def load_at(self, x: float, z: float, phi: float, commit: bool = False) -> tuple[tuple[float, float], float]:
        """((Fx, Fz) on the bucket at the tip, payload mass) at the tip point (x, z) with bucket angle phi,
        plain floats; ``commit`` makes the sample part of the history."""
        state = self._advance(x, z)
        if commit:
            self.history = state
        resistance = sum(_terms(self.cfg, self.soil, state.depth, state.cut_volume, state.horizontal_travel))
        bottom = phi + self.cfg.bucket.bottom_angle_rad
        force = (-resistance * math.cos(bottom), -resistance * math.sin(bottom))
        return force, self.cfg.material.density_kg_m3 * state.cut_volume

    def _evaluate(self, t: float, tip_xz, tip_vel, phi) -> tuple[SoilLoad, _History]:
        t_a, xz_a, vel_a, phi_a = _as_samples(t, tip_xz, tip_vel, phi)
        if t_a.shape[0] != 1:
            raise ValueError(f"t has {t_a.shape[0]} samples: peek and step take one sample (resistance: a path)")
        x, z = xz_a[0].tolist()
        state = self._advance(x, z)
        load = _eq4(self.cfg, self.soil, t_a, vel_a, phi_a, np.array([state.depth]), np.array([state.cut_volume]),
                    np.array([state.horizontal_travel]))
        return load, state

    def peek(self, t: float, tip_xz, tip_vel, phi) -> SoilLoad:
        """Eq. (4) at one sample (arrays of length 1) as if it followed the committed history."""
        return self._evaluate(t, tip_xz, tip_vel, phi)[0]

    def step(self, t: float, tip_xz, tip_vel, phi) -> SoilLoad:
        """Eq. (4) at one sample, which then becomes part of the history."""
        load, self.history = self._evaluate(t, tip_xz, tip_vel, phi)
        return load
