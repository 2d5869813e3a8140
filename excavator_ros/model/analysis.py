"""Run metrics and the paper's claims (section 3.1, Figures 9, 10 and 12).

A :class:`RunSeries` holds the time series one dig produces, as plain SI numpy arrays, whether they come
from the offline pipeline (``DigResult.to_series()``) or from a recorded bag (cli/report.py).
:func:`summarize` turns it into the summary.json metrics:

* ``cut_volume_m3``: the V_s of eq. (4) at the end of the run, from the *achieved* tip path against the muck
  pile (:func:`soil.resistance`: bucket width x the area between face and path, :func:`trajectories.cut_area`);
* ``max_tip_error_m``: largest distance between achieved and commanded tip, the commanded path evaluated at
  the state times by the one spline rule (:func:`trajectories.spline`);
* ``peak_force_N`` / ``peak_force_time_s``: max |F| of each cylinder and when it happens;
* ``peak_power_W`` / ``energy_J``: per cylinder, eq. (5) ``P = |F c_dot|``, and their sum, eq. (6);
  energy is the trapezoid integral of power (:func:`dynamics.energy`);
* ``peak_force_fraction``, ``start_force_N``, ``end_force_N``: when the peak falls (fraction of the run) and
  |F| at the first and last sample (for the claim of Figure 9);
* ``tip_path_length_m``, ``peak_digging_force_N``, ``peak_bucket_load_N``, ``peak_pin_force_N``: length of the
  achieved tip polyline and the largest load magnitudes (pins: the in-plane force);
* ``drift_m`` (force condition only): distance between achieved and commanded tip at the end of the run,
  where open-loop drift has accumulated.

:func:`study_summary` and :func:`paper_claims` compare the runs of the two studies of section 3.1 with the
paper's statements. The acceptance bands are stated in each claim; nothing is tuned to make a claim hold.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping, Sequence

import numpy as np

from excavator_ros.model import dynamics, soil, trajectories
from excavator_ros.model.config import CYLINDER_NAMES, load_config

#: "Peak around the middle of the trajectory" (Figure 9): the peak lies in the middle third of the run.
MIDDLE_BAND = (1.0 / 3.0, 2.0 / 3.0)
#: A rise and a fall count when start and end force are below this fraction of the peak.
RISE_FALL_FRACTION = 0.9
#: "Almost doubles" (Figure 10): ratio within 20 % of 2.
DOUBLING_BAND = (1.6, 2.4)
#: "About 50 % less" (Figure 12): shallow/deep peak-power ratio within 0.4 .. 0.6.
HALVING_BAND = (0.4, 0.6)


@dataclass(eq=False)
class RunSeries:
    """The time series of one dig (N state samples), SI units, base_link axes.

    Joint arrays are (N, 3) in the order boom/stick/bucket joint; cylinder arrays (N, 3) in the order
    boom/stick/bucket cylinder. ``power`` is per cylinder (eq. 5). ``pin_force`` maps "A", "B", "C" to
    (N, 2) ``[fx, fz]`` or (N, 6) wrenches ``[fx, fy, fz, mx, my, mz]``. ``commanded_t`` /
    ``commanded_tip_xz`` is the commanded tip path (may be None when unknown).
    """

    t: np.ndarray
    joint_position: np.ndarray
    joint_velocity: np.ndarray
    joint_effort: np.ndarray
    cylinder_length: np.ndarray
    cylinder_rate: np.ndarray
    cylinder_force: np.ndarray
    power: np.ndarray
    tip_xz: np.ndarray
    commanded_t: np.ndarray | None
    commanded_tip_xz: np.ndarray | None
    digging_force_xz: np.ndarray
    bucket_load_xz: np.ndarray
    pin_force: dict[str, np.ndarray] = field(default_factory=dict)
    profile: str = "custom"
    duration_s: float = float("nan")
    condition: str = "mixed"

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (list, tuple, np.ndarray)):
                setattr(self, f.name, np.ascontiguousarray(value, dtype=float))
        self.pin_force = {name: np.ascontiguousarray(value, dtype=float) for name, value in self.pin_force.items()}
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the field whose shape or values do not fit."""
        n = self.t.shape[0]
        if self.t.ndim != 1 or n < 2:
            raise ValueError(f"RunSeries.t has shape {self.t.shape}: need at least 2 samples")
        if np.any(np.diff(self.t) <= 0.0):
            i = int(np.flatnonzero(np.diff(self.t) <= 0.0)[0]) + 1
            raise ValueError(f"RunSeries.t[{i}] = {self.t[i]}: must be greater than t[{i - 1}]")
        expected = {"joint_position": 3, "joint_velocity": 3, "joint_effort": 3, "cylinder_length": 3,
                    "cylinder_rate": 3, "cylinder_force": 3, "power": 3, "tip_xz": 2,
                    "digging_force_xz": 2, "bucket_load_xz": 2}
        for name, width in expected.items():
            value = getattr(self, name)
            if value.shape != (n, width):
                raise ValueError(f"RunSeries.{name} has shape {value.shape}: must be ({n}, {width})")
        for name, value in self.pin_force.items():
            if value.ndim != 2 or value.shape[0] != n or value.shape[1] not in (2, 6):
                raise ValueError(f"RunSeries.pin_force[{name!r}] has shape {value.shape}: must be ({n}, 2|6)")
        if (self.commanded_t is None) != (self.commanded_tip_xz is None):
            raise ValueError("RunSeries.commanded_t and commanded_tip_xz: give both or neither")
        if self.commanded_t is not None:
            trajectories.check_samples("RunSeries commanded path", self.commanded_t, self.commanded_tip_xz,
                                       np.zeros(self.commanded_t.shape[:1]))

    @property
    def total_power(self) -> np.ndarray:
        """Eq. (6): sum of the cylinder powers, (N,)."""
        return dynamics.total_power(self.power)


# --------------------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------------------

def tip_error(series: RunSeries) -> np.ndarray | None:
    """Distance (m) between achieved and commanded tip at each state time (None without a command).

    The commanded path is evaluated by the spline rule, clipped to its own time span.
    """
    if series.commanded_t is None:
        return None
    t = np.clip(series.t, series.commanded_t[0], series.commanded_t[-1])
    commanded = trajectories.spline(series.commanded_t, series.commanded_tip_xz)(t)
    return np.linalg.norm(series.tip_xz - commanded, axis=1)


def cut_volume(series: RunSeries, cfg) -> float:
    """Volume V_s cut by the achieved tip path (m^3), by the rules of eq. (4) in :mod:`soil`."""
    tip_vel = trajectories.spline(series.t, series.tip_xz)(series.t, 1)
    pitch = series.joint_position.sum(axis=1)
    return float(soil.resistance(cfg, series.t, series.tip_xz, tip_vel, pitch).cut_volume[-1])


def _by_cylinder(values: np.ndarray) -> dict[str, float]:
    return {name: float(v) for name, v in zip(CYLINDER_NAMES, values)}


def summarize(series: RunSeries, cfg) -> dict[str, Any]:
    """The summary.json metrics of one run (see the module docstring)."""
    t = series.t
    force = np.abs(series.cylinder_force)
    peak_index = np.argmax(force, axis=0)
    columns = np.arange(force.shape[1])
    power = np.column_stack((series.power, series.total_power))
    energy = dynamics.energy(t, power)[-1]
    error = tip_error(series)
    keys = (*CYLINDER_NAMES, "total")
    summary: dict[str, Any] = {
        "profile": series.profile,
        "duration_s": float(series.duration_s),
        "condition": series.condition,
        "samples": int(t.shape[0]),
        "cut_volume_m3": cut_volume(series, cfg),
        "max_tip_error_m": None if error is None else float(error.max()),
        "peak_force_N": _by_cylinder(force[peak_index, columns]),
        "peak_force_time_s": _by_cylinder(t[peak_index]),
        "peak_force_fraction": _by_cylinder((t[peak_index] - t[0]) / (t[-1] - t[0])),
        "start_force_N": _by_cylinder(force[0]),
        "end_force_N": _by_cylinder(force[-1]),
        "peak_power_W": {name: float(v) for name, v in zip(keys, power.max(axis=0))},
        "energy_J": {name: float(v) for name, v in zip(keys, energy)},
        "tip_path_length_m": float(np.sum(np.linalg.norm(np.diff(series.tip_xz, axis=0), axis=1))),
        "peak_digging_force_N": float(np.linalg.norm(series.digging_force_xz, axis=1).max()),
        "peak_bucket_load_N": float(np.linalg.norm(series.bucket_load_xz, axis=1).max()),
        "peak_pin_force_N": {name: float(np.linalg.norm(_planar(f), axis=1).max())
                             for name, f in series.pin_force.items()},
    }
    if series.condition == "force":
        summary["drift_m"] = None if error is None else float(error[-1])
    return summary


def _planar(pin_force: np.ndarray) -> np.ndarray:
    """[fx, fz] of a pin force given as (N, 2) or as an (N, 6) wrench [fx, fy, fz, mx, my, mz]."""
    return pin_force if pin_force.shape[1] == 2 else pin_force[:, [0, 2]]


# --------------------------------------------------------------------------------------------------
# The two studies of section 3.1
# --------------------------------------------------------------------------------------------------

def _find(runs: Sequence[Mapping[str, Any]], profile: str, duration: float) -> Mapping[str, Any]:
    for run in runs:
        if run["profile"] == profile and math.isclose(run["duration_s"], duration, rel_tol=1e-9):
            return run
    raise ValueError(f"study: no run with profile {profile!r} and duration {duration} s "
                     f"(have {[(r['profile'], r['duration_s']) for r in runs]})")


def study_summary(runs: Sequence[Mapping[str, Any]], cfg=None) -> dict[str, Any]:
    """The study of section 3.1 from run summaries: the standard profile at the study durations and the
    three profiles at the standard duration.

    Adds ``peak_power_ratio_5s_over_10s`` (shortest over longest study duration, standard profile) and
    ``peak_power_ratio_shallow_over_deep`` (standard duration), both of total peak power.
    """
    cfg = load_config() if cfg is None else cfg
    digging = cfg.digging
    short = _find(runs, digging.standard_profile, min(digging.study_durations_s))
    long = _find(runs, digging.standard_profile, max(digging.study_durations_s))
    deep = _find(runs, "deep", digging.standard_duration_s)
    shallow = _find(runs, "shallow", digging.standard_duration_s)
    by_duration = sorted((_find(runs, digging.standard_profile, d) for d in digging.study_durations_s),
                         key=lambda run: run["duration_s"])
    return {
        "runs": list(runs),
        "standard_profile": digging.standard_profile,
        "standard_duration_s": digging.standard_duration_s,
        "study_durations_s": list(digging.study_durations_s),
        "peak_power_ratio_5s_over_10s": short["peak_power_W"]["total"] / long["peak_power_W"]["total"],
        "peak_power_ratio_shallow_over_deep": shallow["peak_power_W"]["total"] / deep["peak_power_W"]["total"],
        "energy_by_duration_J": {str(run["duration_s"]): run["energy_J"]["total"] for run in by_duration},
    }


def _standard_runs(study: Mapping[str, Any]) -> tuple[Mapping[str, Any], Mapping[str, Any], Mapping[str, Any]]:
    """The standard-profile runs at the standard, shortest and longest study durations."""
    runs, profile = study["runs"], study["standard_profile"]
    return (_find(runs, profile, study["standard_duration_s"]), _find(runs, profile, min(study["study_durations_s"])),
            _find(runs, profile, max(study["study_durations_s"])))


def _peak_force_change(short: Mapping[str, Any], long: Mapping[str, Any]) -> float:
    """Largest relative change of a cylinder's peak force between two runs of the same path."""
    return max(abs(short["peak_force_N"][n] - long["peak_force_N"][n]) / long["peak_force_N"][n]
               for n in CYLINDER_NAMES)


def _quasi_static(study: Mapping[str, Any]) -> str:
    """What the runs say about static versus speed-dependent forces (used in several explanations)."""
    standard, short, long = _standard_runs(study)
    return (f"the peak cylinder forces change by only {100 * _peak_force_change(short, long):.2f} % between the "
            f"{short['duration_s']:g} s and {long['duration_s']:g} s runs, so they are quasi-static: the moment of "
            f"the arm's weight and of the material held (bucket load up to {standard['peak_bucket_load_N'] / 1e3:.0f}"
            f" kN) about the joints; the eq. (4) resistance of the active soil set peaks at only "
            f"{standard['peak_digging_force_N'] / 1e3:.2f} kN")


def _claim_force_shape(study: Mapping[str, Any]) -> dict[str, Any]:
    run = _standard_runs(study)[0]
    measured = {
        name: {"peak_fraction": round(run["peak_force_fraction"][name], 3),
               "start_over_peak": round(run["start_force_N"][name] / run["peak_force_N"][name], 3),
               "end_over_peak": round(run["end_force_N"][name] / run["peak_force_N"][name], 3)}
        for name in CYLINDER_NAMES}
    failing = [name for name, m in measured.items()
               if not (MIDDLE_BAND[0] <= m["peak_fraction"] <= MIDDLE_BAND[1]
                       and m["start_over_peak"] < RISE_FALL_FRACTION and m["end_over_peak"] < RISE_FALL_FRACTION)]
    if failing:
        where = ", ".join(f"{name} peaks at {100 * measured[name]['peak_fraction']:.0f} % of the run"
                          for name in failing)
        why = (f"{where} (criterion: peak in the middle third, start and end below "
               f"{100 * RISE_FALL_FRACTION:.0f} % of it). The shape follows the pose and the growing payload, not "
               f"a soil-load hump: {_quasi_static(study)}")
    else:
        why = (f"every cylinder force rises, peaks in the middle third of the run and falls below "
               f"{100 * RISE_FALL_FRACTION:.0f} % of its peak by the end")
    return {"claim": "Cylinder forces rise gradually, peak around the middle of the trajectory, then fall "
                     "(Figure 9)",
            "paper": "three phases, maximum near the middle",
            "measured": measured, "holds": not failing, "why": why}


def _claim_power_doubles(study: Mapping[str, Any]) -> dict[str, Any]:
    ratio = study["peak_power_ratio_5s_over_10s"]
    holds = DOUBLING_BAND[0] <= ratio <= DOUBLING_BAND[1]
    inertial = " (the inertial part, ~1/duration^2, adds the excess over 2)" if ratio > 2.0 else ""
    why = (f"ratio {ratio:.3f} ({'inside' if holds else 'outside'} {list(DOUBLING_BAND)}): {_quasi_static(study)}; "
           f"every cylinder rate scales with 1/duration, so peak power scales nearly as 1/duration{inertial}")
    return {"claim": "Peak power almost doubles when the digging time is halved (5 s vs 10 s, Figure 10)",
            "paper": "ratio ~2", "measured": round(ratio, 4), "holds": holds, "why": why}


def _claim_shallow_halves(study: Mapping[str, Any]) -> dict[str, Any]:
    ratio = study["peak_power_ratio_shallow_over_deep"]
    holds = HALVING_BAND[0] <= ratio <= HALVING_BAND[1]
    deep = _find(study["runs"], "deep", study["standard_duration_s"])
    shallow = _find(study["runs"], "shallow", study["standard_duration_s"])
    speed_ratio = shallow["tip_path_length_m"] / deep["tip_path_length_m"]
    force_ratio = (max(shallow["peak_force_N"].values()) / max(deep["peak_force_N"].values()))
    why = (f"ratio {ratio:.3f} ({'inside' if holds else 'outside'} {list(HALVING_BAND)}). With the same end time "
           f"the shallow path ({shallow['tip_path_length_m']:.2f} m) is travelled {speed_ratio:.2f} times as fast "
           f"as the deep one ({deep['tip_path_length_m']:.2f} m), and its largest cylinder force is "
           f"{force_ratio:.2f} times the deep path's; "
           f"{_quasi_static(study)}, too small for the thinner cut to pay off")
    return {"claim": "The long, shallow path needs about 50 % less peak power than the short, deep one "
                     "(same end time, full bucket, Figure 12)",
            "paper": "ratio ~0.5", "measured": round(ratio, 4), "holds": holds, "why": why}


def _claim_shorter_more_energy(study: Mapping[str, Any]) -> dict[str, Any]:
    energies = study["energy_by_duration_J"]
    values = list(energies.values())
    holds = all(a > b for a, b in zip(values, values[1:]))
    spread = (max(values) - min(values)) / max(values)
    trend = "falls steadily" if holds else "does not fall steadily"
    why = (f"energy {trend} with duration and varies by only {100 * spread:.2f} %: the work of the quasi-static "
           "forces (weight of arm and material, soil) is fixed by the path, whatever its speed; only the inertial "
           "part, which grows as the path is travelled faster, depends on the duration")
    return {"claim": "Shortening the digging time consumes more energy (Figure 10)",
            "paper": "more energy for shorter digging",
            "measured": {k: round(v, 1) for k, v in energies.items()}, "holds": holds, "why": why}


def paper_claims(study: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Each claim of section 3.1 beside the value measured, whether it holds, and why."""
    return [_claim_force_shape(study), _claim_power_doubles(study), _claim_shallow_halves(study),
            _claim_shorter_more_energy(study)]
