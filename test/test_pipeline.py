"""The offline dig: consistency of its two routes, the force condition, and physics cross-checks."""
import numpy as np
import pytest

from excavator_ros.model import analysis, dynamics, kinematics, pipeline, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import CYLINDER_NAMES, load_config
from excavator_ros.model.trajectories import PathError

RATE_HZ = 200.0     # enough for the invariants below; the 1 kHz default is exercised in one test


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


@pytest.fixture(scope="module")
def medium(arm):
    return pipeline.run_dig(arm, "medium", rate_hz=RATE_HZ)


def test_default_run_is_the_standard_dig_at_the_configured_rate(arm):
    cfg = arm.cfg
    result = pipeline.run_dig(arm)
    assert result.profile == "medium" and result.condition == "mixed"
    assert result.duration_s == cfg.digging.standard_duration_s
    assert result.t.shape == (round(cfg.digging.standard_duration_s * cfg.digging.sample_rate_hz) + 1,)
    assert result.cut_volume[-1] == pytest.approx(cfg.bucket.capacity_m3, rel=1e-6)


def test_run_dig_agrees_with_mixed_from_cylinders(arm, medium):
    """The offline route (soil of the commanded path) and the simulator's route (soil of the tip computed
    from the cylinder lengths) give the same run, first and last samples included.

    The path starts and ends on the muck-pile face, where the tip computed back from the lengths lies about
    1e-15 m either side of it; contact is decided with muck_pile.contact_tolerance_m, so eq. (4)'s friction
    term k_p mu N is the same on both routes there instead of depending on round-off."""
    other = pipeline.mixed_from_cylinders(arm, medium.t, medium.c, medium.cd, medium.cdd,
                                          commanded=medium.commanded, profile=medium.profile)
    np.testing.assert_array_equal(other.soil_load.friction, medium.soil_load.friction)
    np.testing.assert_allclose(other.digging_force_xz, medium.digging_force_xz, rtol=0, atol=1e-6)
    pairs = [(name, getattr(other, name), getattr(medium, name))
             for name in ("q", "qd", "qdd", "tau", "cylinder_force", "chamber_pressure", "power", "tip_xz",
                          "cut_volume", "payload_mass", "energy")]
    pairs += [(f"pin {pin}", other.pin_force[pin], medium.pin_force[pin]) for pin in medium.pin_force]
    for name, theirs, mine in pairs:
        scale = max(np.abs(mine).max(), 1.0)
        np.testing.assert_allclose(theirs, mine, rtol=0, atol=1e-9 * scale, err_msg=name)
    assert other.summary()["energy_J"] == pytest.approx(medium.summary()["energy_J"], rel=1e-9)


def test_a_path_file_gives_the_same_run_as_the_paper_path(arm, medium, tmp_path):
    target = tmp_path / "medium.csv"
    trajectories.save_path_file(target, medium.commanded)
    from_file = pipeline.run_dig(arm, path=target)
    assert from_file.profile == "medium"          # named after the file
    np.testing.assert_allclose(from_file.cylinder_force, medium.cylinder_force, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(from_file.total_power, medium.total_power, rtol=1e-12, atol=1e-9)


def test_summary_is_consistent_with_the_series(arm, medium):
    summary = medium.summary()
    assert summary["samples"] == medium.t.size
    assert summary["cut_volume_m3"] == pytest.approx(arm.cfg.bucket.capacity_m3, rel=1e-6)
    assert summary["max_tip_error_m"] < 1e-9
    total = np.trapezoid(dynamics.total_power(medium.power), medium.t)
    assert summary["energy_J"]["total"] == pytest.approx(total, rel=1e-12)
    assert summary["energy_J"]["total"] == pytest.approx(sum(summary["energy_J"][n] for n in CYLINDER_NAMES))
    for k, name in enumerate(CYLINDER_NAMES):
        assert 0.0 <= summary["peak_force_time_s"][name] <= medium.duration_s
        assert summary["peak_force_N"][name] == pytest.approx(np.abs(medium.cylinder_force[:, k]).max())
        assert summary["peak_power_W"][name] == pytest.approx(medium.power[:, k].max())
    np.testing.assert_allclose(medium.power, np.abs(medium.cylinder_force * medium.cd), rtol=1e-12)
    weight = medium.bucket_load_xz - medium.digging_force_xz
    np.testing.assert_allclose(weight[:, 1], -arm.cfg.gravity_m_s2 * medium.payload_mass, rtol=1e-12)
    assert "drift_m" not in summary


@pytest.mark.parametrize("soil_set", ["table2", "table2_kilo"])
def test_cylinder_work_balances_energy_and_load_work(soil_set):
    """Virtual power: sum F c_dot = d(KE + PE)/dt - F_tip . v_tip + m_p g z_dot_p (the payload's inertia is
    neglected in the model), integrated over the dig. The kilo soil set makes the tip force count."""
    arm = Arm.from_config(load_config(overrides={"soil.active": soil_set}))
    result = pipeline.run_dig(arm, "deep", rate_hz=RATE_HZ)
    cfg, t, q, qd = arm.cfg, result.t, result.q, result.qd
    cylinder_work = np.trapezoid(np.sum(result.cylinder_force * result.cd, axis=1), t)
    kinetic, potential = dynamics.mechanical_energy(arm, q, qd)
    tip_power = np.sum(result.digging_force_xz * kinematics.tip_velocity(arm, q, qd), axis=1)
    payload_z_dot = kinematics.point_velocity(arm, q, qd, "bucket", cfg.bucket.payload_centroid_xz_m)[:, 1]
    payload_power = result.payload_mass * cfg.gravity_m_s2 * payload_z_dot
    expected = (kinetic[-1] + potential[-1] - kinetic[0] - potential[0]
                - np.trapezoid(tip_power, t) + np.trapezoid(payload_power, t))
    scale = np.trapezoid(np.abs(tip_power), t) + np.trapezoid(np.abs(payload_power), t) + abs(potential[-1] - potential[0])
    assert abs(cylinder_work - expected) < 1e-6 * scale     # measured ~1e-7


def test_force_condition_reports_drift_and_reproduces_its_forces(arm):
    rate = 100.0
    reference = pipeline.run_dig(arm, "deep", rate_hz=rate)
    forced = pipeline.run_dig(arm, "deep", rate_hz=rate, condition="force")
    assert forced.condition == "force"
    # the achieved motion, evaluated like a received cylinder trajectory, needs exactly the applied forces
    np.testing.assert_allclose(forced.cylinder_force, reference.cylinder_force, rtol=0,
                               atol=1e-6 * np.abs(reference.cylinder_force).max())
    error = np.linalg.norm(forced.tip_xz - reference.commanded.xz, axis=1)
    assert error[0] < 1e-9                       # it starts on the path
    assert forced.drift_m == pytest.approx(error[-1], abs=1e-12)
    summary = forced.summary()
    assert summary["condition"] == "force"
    assert summary["drift_m"] == pytest.approx(forced.drift_m, abs=1e-9)
    assert summary["max_tip_error_m"] == pytest.approx(error.max(), abs=1e-9)


def test_to_series_carries_the_run(medium):
    series = medium.to_series()
    assert isinstance(series, analysis.RunSeries)
    np.testing.assert_array_equal(series.cylinder_force, medium.cylinder_force)
    np.testing.assert_array_equal(series.joint_effort, medium.tau)
    np.testing.assert_array_equal(series.commanded_tip_xz, medium.commanded.xz)
    assert set(series.pin_force) == {"A", "B", "C"}
    assert (series.profile, series.duration_s, series.condition) == ("medium", medium.duration_s, "mixed")


def test_bad_inputs_are_named(arm, medium):
    with pytest.raises(ValueError, match="condition = 'pressure'"):
        pipeline.run_dig(arm, condition="pressure")
    with pytest.raises(PathError, match="duration = 3.0"):
        pipeline.run_dig(arm, path=medium.commanded, duration=3.0)
    with pytest.raises(PathError, match="profile 'steep'"):
        pipeline.run_dig(arm, "steep")


def test_run_dig_accepts_a_config(arm):
    from_cfg = pipeline.run_dig(arm.cfg, "shallow", rate_hz=50.0)
    from_arm = pipeline.run_dig(arm, "shallow", rate_hz=50.0)
    np.testing.assert_array_equal(from_cfg.cylinder_force, from_arm.cylinder_force)


def test_study_claims_are_computed_and_the_guaranteed_one_holds(arm):
    """The studies of section 3.1 at a low rate. Only what the physics guarantees is asserted: with the
    same path, moving faster needs more peak power. The paper's other statements are reported, not asserted."""
    cfg = arm.cfg
    digging = cfg.digging
    runs = [pipeline.run_dig(arm, digging.standard_profile, d, rate_hz=RATE_HZ).summary()
            for d in digging.study_durations_s]
    runs += [pipeline.run_dig(arm, p, digging.standard_duration_s, rate_hz=RATE_HZ).summary()
             for p in ("deep", "shallow")]
    study = analysis.study_summary(runs, cfg)
    assert study["peak_power_ratio_5s_over_10s"] > 1.0
    claims = analysis.paper_claims(study)
    assert len(claims) == 4
    for claim in claims:
        assert isinstance(claim["holds"], bool) and claim["why"]
