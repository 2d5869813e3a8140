"""Bucket-tip digging paths (paper section 3.1): the 50 deg muck pile, the deep/medium/shallow paths,
user path files, and the one derivative rule used everywhere downstream.

The muck pile
    A straight face rising from its toe (config ``muck_pile.toe_xz_m``, on the ground) at the face angle
    alpha (50 deg, section 3.1) up to the bench height.  Face frame: ``s`` is the distance along the face from
    the toe (unit vector ``u = [cos alpha, sin alpha]``), ``d`` the depth into the pile, normal to the face
    (unit vector ``n = [sin alpha, -cos alpha]``, pointing into the material):
    ``xz = toe + s u + d n``.

The paper's paths (Figures 7 and 11)
    The tip enters the face at the toe, runs under it with ``d(s) = D sin(pi s / L)`` for ``s`` in
    ``[0, L]`` and comes back out on the face.  The cut area between face and path is ``2 D L / pi``;
    the path is designed so that the cut fills the bucket (section 3.1): ``b * 2 D L / pi = V_b``.
    The tip moves at constant speed (section 3.1): the arc length of the curve is an incomplete elliptic
    integral of the second kind, ``S(s) = (L / pi) sqrt(1 + k^2) E(pi s / L | k^2 / (1 + k^2))`` with
    ``k = pi D / L``, and ``s(t)`` solves ``S(s) = S(L) t / T`` by Newton's method (vectorised).
    The bucket angle ``phi = theta1 + theta2 + theta3`` turns linearly with the path fraction ``t / T``.

Limits
    Every sampled path is bounded by config ``digging.max_duration_s`` (a dig pass lasts seconds; a longer
    path is a typo) and ``digging.max_samples`` (an absurd rate would exhaust memory):
    :func:`sample_times` is the one place equally spaced samples are made, and :func:`check_limits` bounds a
    path read from a file, so a bad duration or rate is a PathError naming it and the limit, never a
    MemoryError.

Contact
    A point is *inside* the pile when it lies more than ``muck_pile.contact_tolerance_m`` (1e-9 m) behind the
    face (and between the ground at the toe and the bench top). The paper paths start and end exactly on
    the face; with the tolerance, a tip recomputed from the cylinder lengths (round-off ~1e-15 m) is on the
    face too, so whether eq. (4)'s friction term is on does not depend on round-off.

The one derivative rule
    ``TipPath.derivatives()`` differentiates the *sampled* path with a not-a-knot cubic spline in time, so a
    path that crossed the ROS graph as a nav_msgs/Path gives the same velocities and accelerations as the
    offline run.  The exact derivatives of the paper paths are kept in ``TipPath.analytic`` for tests.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml
from scipy.interpolate import CubicSpline
from scipy.special import ellipeinc

from excavator_ros.model.config import load_config

PATH_FIELDS = ("t", "x", "z", "pitch")
PROFILES = ("deep", "medium", "shallow")


class PathError(ValueError):
    """A tip path (file, message or arguments) that cannot be used; the message names the input."""


class PathDerivatives(NamedTuple):
    """Time derivatives of a tip path: tip velocity/acceleration (N, 2) and bucket-angle rate/acceleration."""

    vel: np.ndarray
    acc: np.ndarray
    phid: np.ndarray
    phidd: np.ndarray


# --------------------------------------------------------------------------------------------------
# The muck pile
# --------------------------------------------------------------------------------------------------

def face_axes(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Toe, along-face unit vector ``u`` and inward unit normal ``n`` of the muck pile, in base_link xz."""
    pile = cfg.muck_pile
    alpha = pile.face_angle_rad
    toe = np.asarray(pile.toe_xz_m, dtype=float)
    return toe, np.array([math.cos(alpha), math.sin(alpha)]), np.array([math.sin(alpha), -math.cos(alpha)])


def face_length(cfg) -> float:
    """Length of the face from the toe up to the bench top (m)."""
    return cfg.muck_pile.bench_height_m / math.sin(cfg.muck_pile.face_angle_rad)


def face_to_xz(cfg, s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Face coordinates (along-face ``s``, inward depth ``d``) -> base_link ``[x, z]`` (shape (..., 2))."""
    toe, u, n = face_axes(cfg)
    return toe + np.asarray(s, dtype=float)[..., None] * u + np.asarray(d, dtype=float)[..., None] * n


@dataclass(frozen=True)
class FaceFrame:
    """The muck-pile face as plain floats: toe, along-face unit vector u, inward normal n, bench top z, contact
    tolerance; its formulas take columns (arrays, or plain floats for the force condition's time stepper)."""

    toe_x: float
    toe_z: float
    u: tuple[float, float]
    n: tuple[float, float]
    top_z: float
    contact_tolerance: float

    @classmethod
    def from_config(cls, cfg) -> "FaceFrame":
        toe, u, n = face_axes(cfg)
        pile = cfg.muck_pile
        return cls(float(toe[0]), float(toe[1]), (float(u[0]), float(u[1])), (float(n[0]), float(n[1])),
                   float(toe[1]) + pile.bench_height_m, pile.contact_tolerance_m)

    def coordinates(self, x, z):
        """Face coordinates (s along the face, d inward) of base_link (x, z)."""
        rx, rz = x - self.toe_x, z - self.toe_z
        return rx * self.u[0] + rz * self.u[1], rx * self.n[0] + rz * self.n[1]

    def depth(self, z, d):
        """Depth beneath the face of a point at height z and inward coordinate d; 0 outside the pile (more
        than the contact tolerance behind the face, above the ground at the toe and below the bench top is
        inside; module docstring)."""
        if isinstance(d, float):
            return d if d > self.contact_tolerance and self.toe_z <= z <= self.top_z else 0.0
        return np.where((d > self.contact_tolerance) & (z >= self.toe_z) & (z <= self.top_z), d, 0.0)


def xz_to_face(cfg, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """base_link ``[x, z]`` (..., 2) -> face coordinates ``(s, d)``, each of shape (...)."""
    xz = np.asarray(xz, dtype=float)
    return FaceFrame.from_config(cfg).coordinates(xz[..., 0], xz[..., 1])


def depth_beneath_face(cfg, xz: np.ndarray) -> np.ndarray:
    """Depth of each point beneath the face, normal to it (m); 0 outside the pile.

    Inside the pile means: behind the face by more than ``muck_pile.contact_tolerance_m``, above the ground
    at the toe and below the bench top.
    """
    xz = np.asarray(xz, dtype=float)
    face = FaceFrame.from_config(cfg)
    return face.depth(xz[..., 1], face.coordinates(xz[..., 0], xz[..., 1])[1])


def cut_area(cfg, xz: np.ndarray) -> np.ndarray:
    """Cumulative area (m^2) between the face and the tip path travelled so far, shape (N,).

    Trapezoid rule of ``depth ds`` along the samples (``ds`` along the face), so a path that runs back along
    the face takes area away again; ``cut_area * bucket width`` is the cut volume V_s of eq. (4).
    """
    xz = np.asarray(xz, dtype=float)
    face = FaceFrame.from_config(cfg)
    s, d = face.coordinates(xz[..., 0], xz[..., 1])
    return area_along_face(s, face.depth(xz[..., 1], d))


def area_along_face(s: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """:func:`cut_area` of samples already in face coordinates: ``s`` along the face and their ``depth``
    (:meth:`FaceFrame.depth`), each (N,)."""
    strips = 0.5 * (depth[1:] + depth[:-1]) * np.diff(s)
    return np.concatenate(([0.0], np.cumsum(strips)))


# --------------------------------------------------------------------------------------------------
# The sampled path
# --------------------------------------------------------------------------------------------------

def spline(t: np.ndarray, values: np.ndarray) -> CubicSpline:
    """The one interpolation rule for sampled time series: a not-a-knot cubic spline along axis 0."""
    return CubicSpline(t, values, axis=0, bc_type="not-a-knot")


def check_samples(source: str, t: np.ndarray, xz: np.ndarray, phi: np.ndarray) -> None:
    """Raise PathError naming ``source``, the field and the sample index when samples are unusable."""
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 0:
        raise PathError(f"{source}: t has shape {t.shape}: must be one-dimensional")
    if n == 0:
        raise PathError(f"{source}: no points: a path needs at least 2")
    if n == 1:
        raise PathError(f"{source}: a single point (t = {t[0]}): a path needs at least 2")
    if xz.shape != (n, 2):
        raise PathError(f"{source}: xz has shape {xz.shape}: must be ({n}, 2) to match t")
    if phi.shape != (n,):
        raise PathError(f"{source}: pitch has shape {phi.shape}: must be ({n},) to match t")
    for name, values in (("t", t), ("x", xz[:, 0]), ("z", xz[:, 1]), ("pitch", phi)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise PathError(f"{source}: {name}[{bad[0]}] = {values[bad[0]]}: must be finite")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise PathError(f"{source}: t[{i}] = {t[i]}: must be greater than t[{i - 1}] = {t[i - 1]}")


@dataclass(frozen=True, eq=False)
class TipPath:
    """A sampled bucket-tip path: times t (N,), tip points xz (N, 2) in base_link, bucket angle phi (N,)."""

    t: np.ndarray
    xz: np.ndarray
    phi: np.ndarray
    name: str = "custom"
    analytic: PathDerivatives | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", np.asarray(self.t, dtype=float))
        object.__setattr__(self, "xz", np.asarray(self.xz, dtype=float))
        object.__setattr__(self, "phi", np.asarray(self.phi, dtype=float))
        self.validate()

    def validate(self, source: str = "path") -> None:
        """Raise PathError naming ``source``, the field and the sample index when the path is unusable."""
        check_samples(source, self.t, self.xz, self.phi)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def arc_length(self) -> float:
        """Length of the polyline through the tip samples (m)."""
        return float(np.sum(np.linalg.norm(np.diff(self.xz, axis=0), axis=1)))

    @cached_property
    def _spline(self) -> CubicSpline:
        return spline(self.t, np.column_stack((self.xz, self.phi)))

    @cached_property
    def _derivatives(self) -> PathDerivatives:
        # At a knot t_i the spline is its piece i at offset 0, whose derivatives are the coefficients times
        # 1! and 2! (exactly what evaluating the spline there gives); the last knot ends the last piece.
        spline = self._spline
        first, second = np.concatenate((spline.c[2], spline(self.t[-1:], 1))), np.concatenate(
            (2.0 * spline.c[1], spline(self.t[-1:], 2)))
        for array in (first, second):
            array.setflags(write=False)
        return PathDerivatives(first[:, :2], second[:, :2], first[:, 2], second[:, 2])

    def derivatives(self) -> PathDerivatives:
        """Velocity and acceleration of tip and bucket angle at the samples (the spline rule; computed once,
        returned read-only)."""
        return self._derivatives

    def resample(self, rate_hz: float, cfg=None) -> "TipPath":
        """The same path (spline rule) at ``round(duration * rate_hz) + 1`` equally spaced samples, within the
        limits of ``cfg`` (default: the default config; :func:`sample_times`)."""
        t = sample_times(_or_default(cfg), float(self.t[0]), float(self.t[-1]), rate_hz)
        values = self._spline(t)
        return TipPath(t, values[:, :2], values[:, 2], name=self.name)


def sample_count(duration: float, rate_hz: float) -> int:
    """Samples of a run including both ends: ``round(duration * rate) + 1`` (at least 2)."""
    return max(int(round(duration * rate_hz)) + 1, 2)


def _or_default(cfg):
    """``cfg``, or the default config when None (for the functions whose config is optional)."""
    return load_config() if cfg is None else cfg


def check_duration(cfg, duration: float, name: str = "duration") -> float:
    """``duration`` (s) as a float; PathError naming ``name`` unless it is finite, > 0 and at most
    ``digging.max_duration_s``."""
    duration = float(duration)
    if not (math.isfinite(duration) and duration > 0.0):
        raise PathError(f"{name} = {duration}: must be a finite number of seconds > 0")
    limit = cfg.digging.max_duration_s
    if duration > limit:
        raise PathError(f"{name} = {duration} s: longer than digging.max_duration_s = {limit:g} s "
                        "(a dig pass lasts seconds)")
    return duration


def _check_sample_total(cfg, samples: float, what: str) -> None:
    """PathError naming ``what`` when ``samples`` exceeds ``digging.max_samples`` (compared as a whole
    number of samples, so exactly ``max_samples`` passes; inf and NaN fail)."""
    cap = cfg.digging.max_samples
    if not (math.isfinite(samples) and round(samples) <= cap):
        raise PathError(f"{what}: {samples:.6g} samples: more than digging.max_samples = {cap}")


def sample_times(cfg, start: float, end: float, rate_hz: float | None = None) -> np.ndarray:
    """Equally spaced times from ``start`` to ``end`` (both included) at ``rate_hz`` (default
    digging.sample_rate_hz), :func:`sample_count` of them. PathError naming the input unless the duration
    ``end - start`` passes :func:`check_duration`, the rate is finite and > 0 and the samples are at most
    ``digging.max_samples``."""
    duration = check_duration(cfg, end - start)
    rate_hz = cfg.digging.sample_rate_hz if rate_hz is None else float(rate_hz)
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise PathError(f"rate_hz = {rate_hz}: must be a finite number > 0")
    _check_sample_total(cfg, duration * rate_hz + 1.0, f"rate_hz = {rate_hz}: {duration} s at {rate_hz} Hz")
    return np.linspace(start, end, sample_count(duration, rate_hz))


def check_limits(cfg, tip_path: "TipPath", source: str = "path") -> None:
    """PathError naming ``source`` when a given path is longer than ``digging.max_duration_s`` or has more
    than ``digging.max_samples`` samples."""
    check_duration(cfg, tip_path.duration, f"{source}: duration t[-1] - t[0]")
    _check_sample_total(cfg, tip_path.t.size, f"{source}: {tip_path.t.size} points")


# --------------------------------------------------------------------------------------------------
# The paper's paths (section 3.1)
# --------------------------------------------------------------------------------------------------

def profile_shape(cfg, profile: str) -> tuple[float, float]:
    """Face length L and depth D of a profile, D from the full bucket: ``b * 2 D L / pi = V_b``."""
    if profile not in cfg.digging.profiles:
        raise PathError(f"profile {profile!r}: unknown: choose one of {', '.join(sorted(cfg.digging.profiles))}")
    length = cfg.digging.profiles[profile].face_length_m
    if length > face_length(cfg):
        raise PathError(f"digging.profiles.{profile}.face_length_m = {length}: longer than the face "
                        f"({face_length(cfg):.3f} m)")
    depth = math.pi * cfg.bucket.capacity_m3 / (2.0 * cfg.bucket.width_m * length)
    return length, depth


def _arc_length(s: np.ndarray, length: float, depth: float) -> np.ndarray:
    """Arc length of ``d = D sin(pi s / L)`` from 0 to s (incomplete elliptic integral)."""
    k2 = (math.pi * depth / length) ** 2
    return length / math.pi * math.sqrt(1.0 + k2) * ellipeinc(math.pi * s / length, k2 / (1.0 + k2))


def _arc_speed(s: np.ndarray, length: float, depth: float) -> np.ndarray:
    """dS/ds = |d xz / ds| = sqrt(1 + k^2 cos^2(pi s / L))."""
    k = math.pi * depth / length
    return np.sqrt(1.0 + (k * np.cos(math.pi * s / length)) ** 2)


def _face_coordinate_at(arc: np.ndarray, length: float, depth: float) -> np.ndarray:
    """Invert S(s) = arc by Newton's method, vectorised.

    Start: linear interpolation in a 65-point table of S. Newton converges quadratically (the error after a
    step is about |S''| / (2 S') times the square of the residual before it, and |S''| / (2 S') S(L) < 1 for
    these curves), so a step taken from a residual below 1e-8 S(L) leaves an error far below 1e-13 S(L).
    """
    table_s = np.linspace(0.0, length, 65)
    table_arc = _arc_length(table_s, length, depth)
    s = np.interp(arc, table_arc, table_s)
    for _ in range(20):
        residual = _arc_length(s, length, depth) - arc
        s = np.clip(s - residual / _arc_speed(s, length, depth), 0.0, length)
        if np.max(np.abs(residual)) < 1e-8 * table_arc[-1]:
            return s
    raise RuntimeError("arc-length inversion did not converge")  # unreachable for a monotone S(s)


def paper_path(cfg, profile: str, duration: float | None = None, rate_hz: float | None = None) -> TipPath:
    """The deep/medium/shallow path of section 3.1, sampled at ``rate_hz`` (default digging.sample_rate_hz).

    ``duration`` defaults to digging.standard_duration_s (7.5 s); duration and rate are bounded by
    :func:`sample_times`. ``TipPath.analytic`` holds the exact derivatives.
    """
    duration = cfg.digging.standard_duration_s if duration is None else float(duration)
    t = sample_times(cfg, 0.0, duration, rate_hz)
    length, depth = profile_shape(cfg, profile)
    spec = cfg.digging.profiles[profile]

    fraction = t / duration
    total_arc = float(_arc_length(np.array(length), length, depth))
    speed = total_arc / duration
    s = _face_coordinate_at(fraction * total_arc, length, depth)

    _, u, n = face_axes(cfg)
    wave = math.pi / length
    sine, cosine = np.sin(wave * s), np.cos(wave * s)
    d = depth * sine
    dd_ds = depth * wave * cosine
    d2d_ds2 = -depth * wave ** 2 * sine
    g = np.sqrt(1.0 + dd_ds ** 2)                 # |dxz/ds|
    g_s = dd_ds * d2d_ds2 / g                      # d|dxz/ds|/ds
    s_dot = speed / g
    s_ddot = -speed ** 2 * g_s / g ** 3
    dxz_ds = u + dd_ds[:, None] * n
    d2xz_ds2 = d2d_ds2[:, None] * n

    pitch_rate = (spec.pitch_end_rad - spec.pitch_start_rad) / duration
    analytic = PathDerivatives(
        vel=dxz_ds * s_dot[:, None],
        acc=d2xz_ds2 * s_dot[:, None] ** 2 + dxz_ds * s_ddot[:, None],
        phid=np.full_like(t, pitch_rate),
        phidd=np.zeros_like(t),
    )
    phi = spec.pitch_start_rad + (spec.pitch_end_rad - spec.pitch_start_rad) * fraction
    return TipPath(t, face_to_xz(cfg, s, d), phi, name=profile, analytic=analytic)


# --------------------------------------------------------------------------------------------------
# User path files (CSV with header t,x,z,pitch; YAML mapping of lists or list of points)
# --------------------------------------------------------------------------------------------------

def _number(source: str, name: str, index: int, value) -> float:
    if isinstance(value, bool):
        raise PathError(f"{source}: {name}[{index}] = {value!r}: must be a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise PathError(f"{source}: {name}[{index}] = {value!r}: must be a number") from None


def _check_columns(source: str, names) -> None:
    names = list(names)
    unknown = [name for name in names if name not in PATH_FIELDS]
    if unknown:
        raise PathError(f"{source}: column {unknown[0]!r}: unknown: the columns are {', '.join(PATH_FIELDS)}")
    missing = [name for name in PATH_FIELDS if name not in names]
    if missing:
        raise PathError(f"{source}: column {missing[0]!r}: missing: the columns are {', '.join(PATH_FIELDS)}")
    if len(set(names)) != len(names):
        duplicated = next(name for name in names if names.count(name) > 1)
        raise PathError(f"{source}: column {duplicated!r}: appears more than once")


def _columns_from_csv(source: str, text: str) -> dict[str, list[float]]:
    rows = [row for row in csv.reader(text.splitlines()) if row and any(cell.strip() for cell in row)]
    if not rows:
        raise PathError(f"{source}: empty: expected a header t,x,z,pitch and at least 2 points")
    header = [cell.strip() for cell in rows[0]]
    _check_columns(source, header)
    columns: dict[str, list[float]] = {name: [] for name in header}
    for index, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise PathError(f"{source}: point {index} has {len(row)} values: expected {len(header)} "
                            f"({','.join(header)})")
        for name, cell in zip(header, row):
            columns[name].append(_number(source, name, index, cell.strip()))
    return columns


def _columns_from_yaml(source: str, text: str) -> dict[str, list[float]]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise PathError(f"{source}: not valid YAML: {str(error).splitlines()[0]}") from None
    if data is None:
        raise PathError(f"{source}: empty: expected t, x, z, pitch lists or a list of points")
    if isinstance(data, dict):
        _check_columns(source, data.keys())
        columns = {}
        for name in PATH_FIELDS:
            values = data[name]
            if not isinstance(values, list):
                raise PathError(f"{source}: {name} = {values!r}: must be a list of numbers")
            columns[name] = [_number(source, name, i, v) for i, v in enumerate(values)]
        lengths = {name: len(values) for name, values in columns.items()}
        if len(set(lengths.values())) > 1:
            name = next(n for n in PATH_FIELDS if lengths[n] != lengths["t"])
            raise PathError(f"{source}: {name} has {lengths[name]} values: t has {lengths['t']}")
        return columns
    if isinstance(data, list):
        columns = {name: [] for name in PATH_FIELDS}
        for index, point in enumerate(data):
            if not isinstance(point, dict):
                raise PathError(f"{source}: point {index} = {point!r}: must be a mapping with t, x, z, pitch")
            try:
                _check_columns(source, point.keys())
            except PathError as error:
                raise PathError(f"{error} (point {index})") from None
            for name in PATH_FIELDS:
                columns[name].append(_number(source, name, index, point[name]))
        return columns
    raise PathError(f"{source}: top level is a {type(data).__name__}: expected t, x, z, pitch lists "
                    "or a list of points")


def load_path_file(path: str | Path, cfg=None) -> TipPath:
    """Read a user tip path: CSV (header t,x,z,pitch) or YAML (.yaml/.yml: lists or a list of points),
    within the limits of ``cfg`` (:func:`check_limits`; None: the default config)."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise PathError(f"{source}: cannot read: {error.strerror or error}") from None
    reader = _columns_from_yaml if path.suffix.lower() in (".yaml", ".yml") else _columns_from_csv
    columns = reader(source, text)
    t = np.array(columns["t"])
    xz = np.column_stack((columns["x"], columns["z"])) if t.size else np.zeros((0, 2))
    phi = np.array(columns["pitch"])
    check_samples(source, t, xz, phi)
    tip_path = TipPath(t, xz, phi, name=path.stem)
    check_limits(_or_default(cfg), tip_path, source)
    return tip_path


def save_path_file(path: str | Path, tip_path: TipPath, overwrite: bool = False) -> None:
    """Write a tip path as CSV or YAML (by suffix), full float precision; refuses an existing file."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: already exists: refusing to overwrite it")
    columns = {"t": tip_path.t, "x": tip_path.xz[:, 0], "z": tip_path.xz[:, 1], "pitch": tip_path.phi}
    if path.suffix.lower() in (".yaml", ".yml"):
        text = yaml.safe_dump({name: [float(v) for v in values] for name, values in columns.items()},
                              default_flow_style=None, width=120)
    else:
        lines = [",".join(PATH_FIELDS)]
        lines += [",".join(repr(float(v)) for v in row) for row in np.column_stack(list(columns.values()))]
        text = "\n".join(lines) + "\n"
    path.write_text(text)
