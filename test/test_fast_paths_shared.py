"""Work shared between the steps of the offline dig (issue 6) gives what computing it afresh gives.

* ``dynamics.energy`` (column-wise running sums) against ``scipy.integrate.cumulative_trapezoid``;
* ``Chain.motion_arrays`` and ``CylinderMap.length_array`` (stacked once, shared) against fresh stacks,
  and ``set_motion`` starting them over;
* the chain's cached levers against a chain that never cached one;
* ``soil.resistance`` (face coordinates computed once) against ``trajectories.depth_beneath_face`` and
  ``trajectories.cut_area``;
* ``chamber_pressures`` against the head / annulus rule written out.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from excavator_ros.model import conditions, cylinders, dynamics, kinematics, pipeline, soil, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config


@pytest.fixture(scope="module")
def arm():
    return Arm.from_config(load_config())


@pytest.fixture(scope="module")
def dig(arm):
    return pipeline.run_dig(arm, "medium")


@pytest.mark.parametrize("columns", [None, 1, 3, 4])
def test_energy_is_scipys_cumulative_trapezoid(columns):
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(1e-3, 2e-3, 401))
    power = rng.normal(0.0, 1e5, (401,) if columns is None else (401, columns))
    reference = cumulative_trapezoid(power, t, axis=0, initial=0.0)
    energy = dynamics.energy(t, power)
    assert energy.shape == reference.shape
    np.testing.assert_array_equal(energy, reference)


def test_motion_arrays_are_stacked_once_and_follow_set_motion(arm, dig):
    chain = kinematics.Chain(arm, dig.q).set_motion(dig.qd, dig.qdd)
    q, qd, qdd = chain.motion_arrays()
    assert chain.motion_arrays()[1] is qd
    for array, reference in ((q, dig.q), (qd, dig.qd), (qdd, dig.qdd)):
        np.testing.assert_array_equal(array, reference)
    chain.set_motion(dig.qd, 2.0 * dig.qdd)
    np.testing.assert_array_equal(chain.motion_arrays()[2], 2.0 * dig.qdd)


def test_length_array_is_the_lengths(arm, dig):
    cylinder_map = cylinders.CylinderMap(arm, kinematics.Chain(arm, dig.q))
    assert cylinder_map.length_array() is cylinder_map.length_array()
    np.testing.assert_array_equal(cylinder_map.length_array(), cylinders.lengths(arm, dig.q))


def test_mixed_still_checks_a_copy_of_the_maps_lengths(arm, dig):
    motion, cylinder_map = conditions.displacement_map(arm, dig.commanded)
    shared = conditions.mixed(arm, motion.t, motion.c, motion.cd, motion.cdd, cylinder_map=cylinder_map)
    copied = conditions.mixed(arm, motion.t, motion.c.copy(), motion.cd, motion.cdd, cylinder_map=cylinder_map)
    np.testing.assert_array_equal(shared.cylinder_force, copied.cylinder_force)
    with pytest.raises(ValueError, match="cylinder_map"):
        conditions.mixed(arm, motion.t, motion.c + 1e-3, motion.cd, motion.cdd, cylinder_map=cylinder_map)


def test_cached_levers_equal_fresh_ones(arm, dig):
    tip = kinematics.tip_local(arm)
    chain = kinematics.Chain(arm, dig.q)
    first = chain.lever(3, tip)
    assert chain.lever(3, tip) is first
    np.testing.assert_array_equal(kinematics.stack_columns(chain.point(3, tip), chain.shape),
                                  kinematics.tip_position(arm, dig.q))
    np.testing.assert_array_equal(kinematics.stack_columns(first, chain.shape),
                                  kinematics.stack_columns(kinematics.Chain(arm, dig.q).lever(3, np.array(tip)),
                                                           chain.shape))


def test_soil_depth_and_volume_are_the_trajectories_functions(arm, dig):
    cfg = arm.cfg
    path = dig.commanded
    load = soil.resistance(cfg, path.t, path.xz, path.derivatives().vel, path.phi)
    np.testing.assert_array_equal(load.depth, trajectories.depth_beneath_face(cfg, path.xz))
    np.testing.assert_array_equal(load.cut_volume,
                                  cfg.bucket.width_m * np.maximum.accumulate(trajectories.cut_area(cfg, path.xz)))


def test_chamber_pressures_are_the_head_and_annulus_rule(arm, dig):
    force = np.concatenate((dig.cylinder_force, -dig.cylinder_force))
    head = np.array([s.count * np.pi / 4.0 * s.bore_m ** 2 for s in arm.cylinder_specs])
    annulus = np.array([s.count * np.pi / 4.0 * (s.bore_m ** 2 - s.rod_m ** 2) for s in arm.cylinder_specs])
    np.testing.assert_array_equal(dynamics.chamber_pressures(arm, force),
                                  np.where(force >= 0.0, force / head, -force / annulus))
