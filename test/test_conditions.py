"""The three simulation conditions (conditions.py): round trips, virtual power, energy, statics."""
import numpy as np
import pytest

from excavator_ros.model import conditions, cylinders, dynamics, kane, kinematics, soil, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


def _dig(arm, duration, samples=None):
    """The standard profile over ``duration`` (same path fractions for every duration when ``samples``)."""
    cfg = arm.cfg
    rate = None if samples is None else (samples - 1) / duration
    path = trajectories.paper_path(cfg, cfg.digging.standard_profile, duration=duration, rate_hz=rate)
    motion = conditions.displacement(arm, path)
    load = soil.resistance(cfg, path.t, path.xz, path.derivatives().vel, path.phi)
    return path, motion, load


@pytest.fixture(scope="module")
def standard_dig(arm):
    return _dig(arm, arm.cfg.digging.standard_duration_s)


def test_displacement_puts_the_tip_on_the_path(arm, standard_dig):
    path, motion, _ = standard_dig
    vel, _, phid, _ = path.derivatives()
    np.testing.assert_allclose(kinematics.tip_position(arm, motion.q), path.xz, atol=1e-9)
    np.testing.assert_allclose(kinematics.tip_velocity(arm, motion.q, motion.qd), vel, atol=1e-9)
    np.testing.assert_allclose(motion.q.sum(axis=1), path.phi, atol=1e-12)
    np.testing.assert_allclose(motion.c, cylinders.lengths(arm, motion.q), rtol=1e-15)
    # cylinder rates are the time derivative of the lengths (central differences, interior samples)
    np.testing.assert_allclose(np.gradient(motion.c, path.t, axis=0)[5:-5], motion.cd[5:-5], atol=1e-5)


def test_displacement_accepts_raw_arrays(arm, standard_dig):
    path, motion, _ = standard_dig
    raw = conditions.TipMotion(path.t, path.xz, *path.derivatives()[:2], path.phi, *path.derivatives()[2:])
    np.testing.assert_allclose(conditions.displacement(arm, raw).q, motion.q, rtol=0, atol=0)


def test_mixed_backends_agree_and_virtual_power_holds(arm, standard_dig):
    path, motion, load = standard_dig
    vec = conditions.mixed(arm, path.t, motion.c, motion.cd, motion.cdd, load)
    ref = conditions.mixed(arm, path.t, motion.c, motion.cd, motion.cdd, load, backend="pinocchio")
    scale = np.abs(ref.cylinder_force).max()
    np.testing.assert_allclose(vec.cylinder_force, ref.cylinder_force, rtol=1e-9, atol=1e-9 * scale)
    for name in dynamics.PIN_NAMES:
        np.testing.assert_allclose(vec.pin_force[name], ref.pin_force[name], rtol=1e-9,
                                   atol=1e-9 * np.abs(ref.pin_force[name]).max())
    # virtual power at every sample: sum F_i cd_i = sum tau_k qd_k
    cylinder_side = np.sum(vec.cylinder_force * vec.cd, axis=1)
    joint_side = np.sum(vec.tau * vec.qd, axis=1)
    np.testing.assert_allclose(cylinder_side, joint_side, rtol=1e-9, atol=1e-9 * np.abs(joint_side).max())
    np.testing.assert_allclose(vec.total_power, np.abs(vec.cylinder_force * vec.cd).sum(axis=1), rtol=1e-15)
    assert np.all(np.diff(vec.energy) >= 0.0) and vec.energy[-1] > 0.0


def test_force_then_mixed_returns_the_input_forces(arm, standard_dig):
    """(a) with prescribed forces and load, then (c) on its cylinder output: the same forces."""
    path, motion, load = standard_dig
    n = 51                                                   # 0.5 s, output every 10 ms, RK4 step 1 ms
    t = np.linspace(0.0, 0.5, n)
    q0 = motion.q[2000]
    tip = np.tile(load.force_xz[2000], (n, 1)) * (1.0 + 0.5 * np.sin(4.0 * t))[:, None]
    payload = np.full(n, load.payload_mass[2000])
    static = kane.static_cylinder_forces(arm, q0, tip[0], payload[0])
    applied = static * (1.0 + 0.02 * np.sin(2.0 * np.pi * t)[:, None] * np.array([1.0, -1.0, 0.5]))
    prescribed = conditions.TipLoad(tip, payload)
    run = conditions.force(arm, t, applied, q0, np.zeros(3), conditions.prescribed_load(t, prescribed), dt=1e-3)
    assert np.abs(run.q - q0).max() > 1e-4                   # it did move
    back = conditions.mixed(arm, t, run.c, run.cd, run.cdd, prescribed)
    np.testing.assert_allclose(back.cylinder_force, applied, rtol=1e-6)
    np.testing.assert_allclose(back.q, run.q, atol=1e-9)


def test_passive_arm_conserves_energy(arm):
    """No cylinder force, gravity only: kinetic + potential (Pinocchio) constant over 2 s at 1 kHz."""
    t = np.linspace(0.0, 2.0, 2001)
    q0 = 0.5 * (arm.joint_lower + arm.joint_upper)
    run = conditions.force(arm, t, np.zeros((t.size, 3)), q0, np.zeros(3), dt=1e-3)
    kinetic, potential = dynamics.mechanical_energy(arm, run.q, run.qd)
    total = kinetic + potential
    exchanged = np.ptp(potential)
    assert exchanged > 1e5                                   # the arm really falls
    assert np.abs(total - total[0]).max() <= 1e-6 * exchanged


def test_static_forces_hold_the_loaded_arm_still(arm, standard_dig):
    _, motion, load = standard_dig
    k = 3750
    q0 = motion.q[k]
    tip, payload = load.force_xz[k], load.payload_mass[k]
    static = kane.static_cylinder_forces(arm, q0, tip, payload)
    t = np.linspace(0.0, 1.5, 151)
    prescribed = conditions.prescribed_load(t, conditions.TipLoad(np.tile(tip, (151, 1)), np.full(151, payload)))
    held = conditions.force(arm, t, lambda time: static, q0, np.zeros(3), prescribed, dt=2e-3)
    assert np.abs(held.q - q0).max() < 1e-8
    weaker = static * np.array([0.99, 1.0, 1.0])
    dropped = conditions.force(arm, t[:51], lambda time: weaker, q0, np.zeros(3), prescribed, dt=2e-3)
    assert np.abs(dropped.q - q0).max() > 1e-3               # the same check fails for wrong forces


def test_slower_digging_tends_to_the_static_forces(arm):
    """Same path, longer durations: F - F_static shrinks as 1 / T^2 (all dynamic terms scale so)."""
    deviations = []
    for duration in (5.0, 10.0, 20.0):
        path, motion, load = _dig(arm, duration, samples=1501)
        result = conditions.mixed(arm, path.t, motion.c, motion.cd, motion.cdd, load)
        static = kane.static_cylinder_forces(arm, motion.q, load.force_xz, load.payload_mass)
        deviations.append((result.cylinder_force - static) * duration ** 2)
        assert np.abs(result.cylinder_force - static).max() > 0.0
    np.testing.assert_allclose(deviations[1], deviations[0], rtol=1e-6, atol=1e-6 * np.abs(deviations[0]).max())
    np.testing.assert_allclose(deviations[2], deviations[0], rtol=1e-6, atol=1e-6 * np.abs(deviations[0]).max())


def test_soil_coupled_force_run_follows_the_dig(arm, standard_dig):
    """(c)'s forces for the dig fed back to (a) with the muck pile coupled: the tip stays on the path."""
    path, motion, load = standard_dig
    n = 501
    result = conditions.mixed(arm, path.t[:n], motion.c[:n], motion.cd[:n], motion.cdd[:n],
                              conditions.TipLoad(load.force_xz[:n], load.payload_mass[:n]))
    run = conditions.force(arm, path.t[:n], result.cylinder_force, motion.q[0], motion.qd[0],
                           conditions.SoilCoupledLoad(arm), dt=1e-3)
    np.testing.assert_allclose(kinematics.tip_position(arm, run.q), path.xz[:n], atol=1e-6)
    np.testing.assert_allclose(run.payload_mass, load.payload_mass[:n], rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(run.tip_force, load.force_xz[:n], rtol=1e-4, atol=1e-3)
    assert run.payload_mass[-1] > 0.0


def test_bad_inputs_are_named(arm, standard_dig):
    path, motion, load = standard_dig
    with pytest.raises(ValueError, match=r"load has force_xz \(10, 2\)"):
        conditions.mixed(arm, path.t, motion.c, motion.cd, motion.cdd, conditions.TipLoad(load.force_xz[:10],
                                                                                            load.payload_mass))
    with pytest.raises(ValueError, match=r"t\[2\] = 0.0"):
        conditions.force(arm, [0.0, 0.1, 0.0], np.zeros((3, 3)), motion.q[0], np.zeros(3))
    with pytest.raises(ValueError, match="dt = -0.001"):
        conditions.force(arm, [0.0, 0.1], np.zeros((2, 3)), motion.q[0], np.zeros(3), dt=-1e-3)
    with pytest.raises(ValueError, match="cylinder_force has 2 samples"):
        conditions.force(arm, [0.0, 0.1, 0.2], np.zeros((2, 3)), motion.q[0], np.zeros(3))
    with pytest.raises(kinematics.ReachError):
        too_long = motion.c.copy()
        too_long[7, 0] = 1e3
        conditions.mixed(arm, path.t, too_long, motion.cd, motion.cdd)
