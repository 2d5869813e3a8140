"""Run metrics from hand-made series with known answers, and the study/claims bookkeeping."""
import math

import numpy as np
import pytest

from excavator_ros.model import analysis, trajectories
from excavator_ros.model.analysis import RunSeries
from excavator_ros.model.config import CYLINDER_NAMES, load_config


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def make_series(cfg, condition="mixed", n=801, duration=4.0):
    """A run whose peaks, energy and tip error are known in closed form."""
    t = np.linspace(0.0, duration, n)
    path = trajectories.paper_path(cfg, "medium", duration=duration, rate_hz=(n - 1) / duration)
    amplitude = np.array([3.0e6, 2.0e6, 1.0e6])
    peak_at = np.array([0.5, 0.25, 0.75]) * duration
    # Bumps with their maximum |F| at peak_at; the stick force is negative (pulling) to check |F|.
    force = amplitude * np.exp(-((t[:, None] - peak_at) / 0.4) ** 2) * np.array([1.0, -1.0, 1.0])
    power = np.column_stack((1000.0 * t, 2000.0 * (duration - t), np.full(n, 500.0)))  # linear: trapz exact
    offset = 0.01 * np.sin(math.pi * t / duration)                                   # max 0.01 at t = T/2
    tip = path.xz + offset[:, None] * np.array([0.0, 1.0])
    pins = {"A": np.column_stack((t, 0 * t, 2 * t, 0 * t, 0 * t, 0 * t)), "B": np.column_stack((3 * t, 4 * t))}
    zeros = np.zeros((n, 3))
    return RunSeries(
        t=t, joint_position=zeros, joint_velocity=zeros, joint_effort=zeros, cylinder_length=zeros,
        cylinder_rate=zeros, cylinder_force=force, power=power, tip_xz=tip,
        commanded_t=path.t[::4], commanded_tip_xz=path.xz[::4],
        digging_force_xz=np.column_stack((3.0 * t, 4.0 * t)), bucket_load_xz=np.zeros((n, 2)),
        pin_force=pins, profile="medium", duration_s=duration, condition=condition)


def test_summary_finds_the_known_peaks_energy_and_tip_error(cfg):
    duration = 4.0
    series = make_series(cfg, duration=duration)
    summary = analysis.summarize(series, cfg)
    assert summary["samples"] == 801 and summary["profile"] == "medium" and summary["condition"] == "mixed"
    assert summary["duration_s"] == duration
    for name, amplitude, when in zip(CYLINDER_NAMES, (3.0e6, 2.0e6, 1.0e6), (0.5, 0.25, 0.75)):
        assert summary["peak_force_N"][name] == pytest.approx(amplitude, rel=1e-12)
        assert summary["peak_force_time_s"][name] == pytest.approx(when * duration, abs=1e-12)
        assert summary["peak_force_fraction"][name] == pytest.approx(when, abs=1e-12)
    expected_energy = {"boom_cylinder": 1000.0 * duration ** 2 / 2, "stick_cylinder": 2000.0 * duration ** 2 / 2,
                       "bucket_cylinder": 500.0 * duration}
    expected_energy["total"] = sum(expected_energy.values())
    for name, value in expected_energy.items():
        assert summary["energy_J"][name] == pytest.approx(value, rel=1e-12)
    assert summary["peak_power_W"]["boom_cylinder"] == pytest.approx(1000.0 * duration)
    assert summary["peak_power_W"]["stick_cylinder"] == pytest.approx(2000.0 * duration)
    # total = 1000 t + 2000 (T - t) + 500 is largest at t = 0
    assert summary["peak_power_W"]["total"] == pytest.approx(2000.0 * duration + 500.0)
    # commanded is a coarser copy of the same path: the spline rule puts it back within ~1e-9 m
    assert summary["max_tip_error_m"] == pytest.approx(0.01, abs=1e-6)
    assert summary["peak_digging_force_N"] == pytest.approx(5.0 * duration)
    assert summary["tip_path_length_m"] == pytest.approx(np.linalg.norm(np.diff(series.tip_xz, axis=0), axis=1).sum())
    assert summary["peak_pin_force_N"]["A"] == pytest.approx(math.hypot(1.0, 2.0) * duration)
    assert summary["peak_pin_force_N"]["B"] == pytest.approx(5.0 * duration)
    assert "drift_m" not in summary


def test_cut_volume_is_taken_from_the_achieved_path(cfg):
    series = make_series(cfg)
    expected = trajectories.cut_area(cfg, series.tip_xz)[-1] * cfg.bucket.width_m
    assert analysis.summarize(series, cfg)["cut_volume_m3"] == pytest.approx(expected, rel=1e-12)
    # the offset lifts the tip by up to 1 cm, so less than the full bucket is cut
    assert expected < cfg.bucket.capacity_m3


def test_force_runs_report_the_final_drift(cfg):
    series = make_series(cfg, condition="force")
    series.tip_xz[-1] += [0.3, 0.4]
    summary = analysis.summarize(series, cfg)
    assert summary["drift_m"] == pytest.approx(0.5, abs=1e-9)
    assert summary["max_tip_error_m"] == pytest.approx(0.5, abs=1e-9)


def test_no_commanded_path_means_no_tip_error(cfg):
    series = make_series(cfg)
    series.commanded_t = series.commanded_tip_xz = None
    assert analysis.summarize(series, cfg)["max_tip_error_m"] is None


def test_run_series_rejects_mismatched_shapes(cfg):
    good = make_series(cfg)
    fields = {name: getattr(good, name) for name in good.__dataclass_fields__}
    with pytest.raises(ValueError, match="cylinder_force has shape"):
        RunSeries(**{**fields, "cylinder_force": np.zeros((5, 3))})
    with pytest.raises(ValueError, match=r"t\[3\]"):
        RunSeries(**{**fields, "t": np.r_[good.t[:3], good.t[2], good.t[4:]]})
    with pytest.raises(ValueError, match="pin_force\\['C'\\]"):
        RunSeries(**{**fields, "pin_force": {"C": np.zeros((good.t.size, 4))}})
    with pytest.raises(ValueError, match="both or neither"):
        RunSeries(**{**fields, "commanded_t": None})
    with pytest.raises(ValueError, match=r"commanded path: t\[1\]"):
        RunSeries(**{**fields, "commanded_t": np.zeros(good.commanded_t.size)})
    with pytest.raises(ValueError, match="commanded path: xz has shape"):
        RunSeries(**{**fields, "commanded_tip_xz": good.commanded_tip_xz[:-1]})


def synthetic_summary(profile, duration, peak_total, energy_total):
    return {"profile": profile, "duration_s": duration, "peak_power_W": {"total": peak_total},
            "energy_J": {"total": energy_total},
            "peak_force_fraction": dict.fromkeys(CYLINDER_NAMES, 0.5),
            "peak_force_N": dict.fromkeys(CYLINDER_NAMES, 10.0),
            "start_force_N": dict.fromkeys(CYLINDER_NAMES, 5.0),
            "end_force_N": dict.fromkeys(CYLINDER_NAMES, 5.0),
            "tip_path_length_m": 4.0, "peak_bucket_load_N": 1e5, "peak_digging_force_N": 1e3}


def synthetic_study(cfg, short_peak, shallow_peak, energies):
    std = cfg.digging.standard_profile
    durations = sorted(cfg.digging.study_durations_s)
    runs = [synthetic_summary(std, d, peak, e) for d, peak, e in zip(durations, (short_peak, 150.0, 100.0), energies)]
    runs += [synthetic_summary("deep", cfg.digging.standard_duration_s, 200.0, 1.0),
             synthetic_summary("shallow", cfg.digging.standard_duration_s, shallow_peak, 1.0)]
    return analysis.study_summary(runs, cfg)


def test_study_ratios_and_claim_flags_follow_the_numbers(cfg):
    study = synthetic_study(cfg, short_peak=200.0, shallow_peak=100.0, energies=(3.0, 2.0, 1.0))
    assert study["peak_power_ratio_5s_over_10s"] == pytest.approx(2.0)
    assert study["peak_power_ratio_shallow_over_deep"] == pytest.approx(0.5)
    claims = analysis.paper_claims(study)
    assert [c["holds"] for c in claims] == [True, True, True, True]
    for claim in claims:
        assert set(claim) == {"claim", "paper", "measured", "holds", "why"} and claim["why"]

    study = synthetic_study(cfg, short_peak=300.0, shallow_peak=190.0, energies=(1.0, 2.0, 3.0))
    assert [c["holds"] for c in analysis.paper_claims(study)] == [True, False, False, False]


def test_force_shape_claim_fails_for_a_peak_at_the_end(cfg):
    study = synthetic_study(cfg, short_peak=200.0, shallow_peak=100.0, energies=(3.0, 2.0, 1.0))
    standard = next(r for r in study["runs"] if r["profile"] == cfg.digging.standard_profile
                    and r["duration_s"] == cfg.digging.standard_duration_s)
    standard["peak_force_fraction"]["stick_cylinder"] = 1.0
    claim = analysis.paper_claims(study)[0]
    assert not claim["holds"] and "stick_cylinder" in claim["why"]


def test_study_without_a_needed_run_names_it(cfg):
    with pytest.raises(ValueError, match="profile 'deep'"):
        analysis.study_summary([synthetic_summary(cfg.digging.standard_profile, d, 1.0, 1.0)
                                for d in cfg.digging.study_durations_s], cfg)
