"""Energy- or peak-power-optimal digging paths (issue 8), the pure part.

The paper (section 3.1, Figures 11-12) compares three hand-made paths -- deep, medium, shallow -- that end
at the same time with a full bucket, and finds that the long shallow one needs about half the peak power
of the short deep one. Here scipy searches the whole family those paths belong to.

Parametrisation (:class:`PathShape`), in the face frame of the 50 deg muck pile
(:func:`trajectories.face_axes`: ``s`` along the face from the toe, ``d`` depth normal to it)::

    d(s) = D sin(pi s / L) exp( sum_k a_k P_k(2 s / L - 1) ),   s in [0, L]

``P_k`` are Legendre polynomials (k = 1..K): ``a_1`` tilts the cut towards the toe or the bench top,
``a_2`` makes it flatter-bottomed or more pointed. The path enters the face at the toe and leaves it at
``s = L``; the depth is positive inside by construction. ``D`` follows from the full bucket, as for the
paper's paths: ``b * int_0^L d(s) ds = V_b`` (Gauss-Legendre quadrature), so every candidate cuts the bucket
capacity; with all ``a_k = 0`` the path *is* the paper's sine path of face length ``L``. As in section 3.1 the
tip moves at constant speed along the curve (arc length by quadrature, inverted by a monotone spline)
and the bucket angle turns linearly in time from ``pitch_start`` to ``pitch_end``; the end time is the
run's duration. The free variables are ``(L, a_1..a_K, pitch_start, pitch_end)``.

Every candidate runs through the same pipeline as everything else (:func:`pipeline.run_dig` with the
candidate :class:`TipPath`: inverse kinematics, cylinder strokes, Alekseeva load eq. (4), mixed condition,
power eqs. (5)-(6)); its objective is the summary's ``energy_J.total`` or ``peak_power_W.total``. A candidate
that leaves the pile (the cut volume measured by :func:`trajectories.cut_area` differs from ``V_b``) or that
the arm cannot follow (ReachError: reach, joint or stroke limits) gets a penalty above every feasible value,
so the bounded Nelder-Mead search (:func:`optimize_path`) stays feasible. It starts from the best of the
paper's three paths, so its result is never worse than that path.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.polynomial import legendre
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize

from excavator_ros.model import trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.pipeline import DigResult, run_dig
from excavator_ros.model.sweep import flatten
from excavator_ros.model.trajectories import TipPath

#: The objectives: name -> flattened summary key (summary.json).
OBJECTIVES: Mapping[str, str] = {"energy": "energy_J.total", "peak_power": "peak_power_W.total"}
#: Legendre terms of the depth modulation.
SHAPE_TERMS = 2
#: Search bounds: face length as a fraction of the whole face; |a_k|; |pitch| (rad).
LENGTH_FRACTION_BOUNDS = (0.25, 1.0)
SHAPE_BOUND = 2.0
PITCH_BOUND = 0.5 * math.pi
#: Size of the first Nelder-Mead simplex per variable: face length fraction, a_k, pitch (rad).
SIMPLEX_STEPS = (0.08, 0.4, 0.15)
#: A candidate whose cut volume differs from the bucket capacity by more than this fraction is infeasible.
VOLUME_TOLERANCE = 0.01
#: Penalty of an infeasible candidate, in units of the starting objective value (plus its violation).
PENALTY_FACTOR = 10.0
#: Quadrature nodes (depth integral) and arc-length grid points per path.
QUADRATURE_NODES = 64
ARC_GRID_POINTS = 2001


@dataclass(frozen=True)
class PathShape:
    """One candidate path: face length L (m), Legendre coefficients a_1..a_K, pitch at start and end (rad)."""

    face_length_m: float
    shape: tuple[float, ...]
    pitch_start_rad: float
    pitch_end_rad: float

    @classmethod
    def from_profile(cls, cfg, profile: str, terms: int = SHAPE_TERMS) -> "PathShape":
        """The paper's deep / medium / shallow path (config digging.profiles) as a PathShape (all a_k = 0)."""
        spec = cfg.digging.profiles[profile]
        return cls(spec.face_length_m, (0.0,) * terms, spec.pitch_start_rad, spec.pitch_end_rad)

    @classmethod
    def from_vector(cls, x: Sequence[float]) -> "PathShape":
        """Inverse of :meth:`vector`."""
        x = [float(v) for v in x]
        return cls(x[0], tuple(x[1:-2]), x[-2], x[-1])

    def vector(self) -> np.ndarray:
        """``[L, a_1..a_K, pitch_start, pitch_end]``."""
        return np.array([self.face_length_m, *self.shape, self.pitch_start_rad, self.pitch_end_rad])

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready parameters."""
        return {"face_length_m": self.face_length_m, "legendre_coefficients": list(self.shape),
                "pitch_start_rad": self.pitch_start_rad, "pitch_end_rad": self.pitch_end_rad}


def _log_modulation(shape: PathShape, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """g(s) = sum_k a_k P_k(2 s / L - 1) and dg/ds."""
    coefficients = np.concatenate(([0.0], shape.shape))
    x = 2.0 * np.asarray(s, dtype=float) / shape.face_length_m - 1.0
    g = legendre.legval(x, coefficients)
    dg = legendre.legval(x, legendre.legder(coefficients)) * 2.0 / shape.face_length_m
    return g, dg


def _unit_depth(shape: PathShape, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth and slope d/ds of the profile with D = 1."""
    wave = math.pi / shape.face_length_m
    g, dg = _log_modulation(shape, s)
    envelope = np.exp(g)
    return np.sin(wave * s) * envelope, (wave * np.cos(wave * s) + np.sin(wave * s) * dg) * envelope


def full_bucket_depth(cfg, shape: PathShape) -> float:
    """D such that ``b * int_0^L d(s) ds`` is the bucket capacity (Gauss-Legendre quadrature)."""
    nodes, weights = legendre.leggauss(QUADRATURE_NODES)
    half = 0.5 * shape.face_length_m
    area_per_depth = half * float(weights @ _unit_depth(shape, half * (nodes + 1.0))[0])
    return cfg.bucket.capacity_m3 / (cfg.bucket.width_m * area_per_depth)


def depth_profile(cfg, shape: PathShape, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth d(s) beneath the face (m) and its slope dd/ds at face coordinates ``s``."""
    depth = full_bucket_depth(cfg, shape)
    unit, slope = _unit_depth(shape, np.asarray(s, dtype=float))
    return depth * unit, depth * slope


def shaped_path(cfg, shape: PathShape, duration: float, rate_hz: float | None = None,
                name: str = "optimised") -> TipPath:
    """The candidate as a TipPath: constant tip speed, pitch linear in time, ``duration`` s long.

    Raises PathError when the face length is not in (0, whole face] or the duration / rate is refused by
    :func:`trajectories.sample_times`.
    """
    t = trajectories.sample_times(cfg, 0.0, duration, rate_hz)
    whole_face = trajectories.face_length(cfg)
    if not 0.0 < shape.face_length_m <= whole_face:
        raise trajectories.PathError(f"face_length_m = {shape.face_length_m}: must be in (0, {whole_face:.3f}] "
                                     "(the face from toe to bench top)")
    grid = np.linspace(0.0, shape.face_length_m, ARC_GRID_POINTS)
    _, slope = depth_profile(cfg, shape, grid)
    speed = np.sqrt(1.0 + slope ** 2)                                   # |d xz / ds|: s and d are orthonormal
    arc = np.concatenate(([0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(grid))))
    fraction = t / duration
    s = np.clip(CubicSpline(arc, grid)(fraction * arc[-1]), 0.0, shape.face_length_m)
    d, _ = depth_profile(cfg, shape, s)
    phi = shape.pitch_start_rad + (shape.pitch_end_rad - shape.pitch_start_rad) * fraction
    return TipPath(t, trajectories.face_to_xz(cfg, s, d), phi, name=name)


def objective_value(result: DigResult, objective: str) -> float:
    """The objective of a finished run: its summary's ``energy_J.total`` or ``peak_power_W.total``."""
    return float(flatten(result.summary())[OBJECTIVES[objective]])


@dataclass
class Evaluation:
    """One candidate: its objective (None if infeasible), why it is infeasible, its path and its run."""

    shape: PathShape
    value: float | None
    reason: str = ""
    path: TipPath | None = field(default=None, repr=False)
    result: DigResult | None = field(default=None, repr=False)
    cut_volume_m3: float = float("nan")


def evaluate_path(arm: Arm, path: TipPath, shape: PathShape, objective: str) -> Evaluation:
    """Run a sampled tip path through :func:`run_dig`; infeasible (off the pile, out of reach) -> value None."""
    cfg = arm.cfg
    volume = float(trajectories.cut_area(cfg, path.xz)[-1] * cfg.bucket.width_m)
    if abs(volume - cfg.bucket.capacity_m3) > VOLUME_TOLERANCE * cfg.bucket.capacity_m3:
        return Evaluation(shape, None, f"cut volume {volume:.3f} m^3 != bucket capacity "
                                       f"{cfg.bucket.capacity_m3} m^3 (the path leaves the pile)", path=path,
                          cut_volume_m3=volume)
    try:
        result = run_dig(arm, duration=path.duration, path=path)
    except ValueError as exc:                                       # ReachError: reach, joint or stroke limit
        return Evaluation(shape, None, f"{type(exc).__name__}: {' '.join(str(exc).split())}", path=path,
                          cut_volume_m3=volume)
    return Evaluation(shape, objective_value(result, objective), path=path, result=result, cut_volume_m3=volume)


def evaluate(arm: Arm, shape: PathShape, objective: str, duration: float, rate_hz: float | None = None,
             name: str = "optimised") -> Evaluation:
    """Run one candidate (:func:`shaped_path`) through :func:`evaluate_path`."""
    try:
        path = shaped_path(arm.cfg, shape, duration, rate_hz, name=name)
    except ValueError as exc:
        return Evaluation(shape, None, f"{type(exc).__name__}: {exc}")
    return evaluate_path(arm, path, shape, objective)


def paper_path_evaluations(arm: Arm, objective: str, duration: float,
                           rate_hz: float | None = None) -> dict[str, Evaluation]:
    """The paper's deep, medium and shallow paths (:func:`trajectories.paper_path`), run as they are."""
    cfg = arm.cfg
    return {profile: evaluate_path(arm, trajectories.paper_path(cfg, profile, duration, rate_hz),
                                   PathShape.from_profile(cfg, profile), objective)
            for profile in trajectories.PROFILES}


def search_bounds(cfg, terms: int = SHAPE_TERMS) -> list[tuple[float, float]]:
    """Bounds of ``[L, a_1..a_K, pitch_start, pitch_end]``."""
    whole_face = trajectories.face_length(cfg)
    length = (LENGTH_FRACTION_BOUNDS[0] * whole_face, LENGTH_FRACTION_BOUNDS[1] * whole_face)
    return [length, *[(-SHAPE_BOUND, SHAPE_BOUND)] * terms, (-PITCH_BOUND, PITCH_BOUND), (-PITCH_BOUND, PITCH_BOUND)]


def initial_simplex(cfg, start: PathShape) -> np.ndarray:
    """Nelder-Mead's first simplex: the start and one step along each variable (kept inside the bounds)."""
    x0 = start.vector()
    length_step, shape_step, pitch_step = SIMPLEX_STEPS
    steps = [length_step * trajectories.face_length(cfg), *[shape_step] * len(start.shape), pitch_step, pitch_step]
    bounds = search_bounds(cfg, len(start.shape))
    simplex = [x0]
    for index, step in enumerate(steps):
        vertex = x0.copy()
        low, high = bounds[index]
        vertex[index] = x0[index] - step if x0[index] + step > high else x0[index] + step
        vertex[index] = min(max(vertex[index], low), high)
        simplex.append(vertex)
    return np.array(simplex)


@dataclass
class OptimisationResult:
    """The optimum, the paper's paths it is compared with, and the search history."""

    objective: str
    duration: float
    optimum: Evaluation
    paper: dict[str, Evaluation]
    start_profile: str
    evaluations: int
    history: list[tuple[list[float], float | None]]
    message: str

    def improvement(self) -> dict[str, float]:
        """Objective decrease of the optimum relative to each feasible paper path (fraction, > 0 = better)."""
        return {name: 1.0 - self.optimum.value / evaluation.value
                for name, evaluation in self.paper.items() if evaluation.value}


def optimize_path(arm: Arm, objective: str, duration: float | None = None, rate_hz: float | None = None,
                  max_evaluations: int = 200, callback: Callable[[Evaluation], None] | None = None
                  ) -> OptimisationResult:
    """Minimise ``objective`` ("energy" or "peak_power") over :class:`PathShape` with bounded Nelder-Mead.

    Starts from the best feasible paper path; ``max_evaluations`` bounds the candidate runs of the search.
    Raises ValueError for an unknown objective or when none of the paper's paths is feasible.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective {objective!r}: unknown: choose one of {', '.join(OBJECTIVES)}")
    cfg = arm.cfg
    duration = cfg.digging.standard_duration_s if duration is None else float(duration)
    paper = paper_path_evaluations(arm, objective, duration, rate_hz)
    feasible = {name: e for name, e in paper.items() if e.value is not None}
    if not feasible:
        reasons = "; ".join(f"{name}: {e.reason}" for name, e in paper.items())
        raise ValueError(f"no paper path is feasible for duration {duration} s ({reasons})")
    start_profile = min(feasible, key=lambda name: feasible[name].value)
    start = paper[start_profile]
    best = start
    history: list[tuple[list[float], float | None]] = []
    penalty = PENALTY_FACTOR * start.value

    def cost(x: np.ndarray) -> float:
        nonlocal best
        evaluation = evaluate(arm, PathShape.from_vector(x), objective, duration, rate_hz)
        history.append((x.tolist(), evaluation.value))
        if callback is not None:
            callback(evaluation)
        if evaluation.value is None:
            excess = abs(evaluation.cut_volume_m3 / cfg.bucket.capacity_m3 - 1.0)
            return penalty * (1.0 + (excess if math.isfinite(excess) else 1.0))
        if evaluation.value < best.value:
            best = evaluation
        return evaluation.value

    outcome = minimize(cost, start.shape.vector(), method="Nelder-Mead", bounds=search_bounds(cfg, SHAPE_TERMS),
                       options={"maxfev": max_evaluations, "initial_simplex": initial_simplex(cfg, start.shape),
                                "xatol": 1e-3, "fatol": 1e-4 * start.value})
    return OptimisationResult(objective, duration, best, paper, start_profile, len(history), history,
                              str(outcome.message))
