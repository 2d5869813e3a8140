"""Each node alone, as a real process on its own ROS domain, probed from the test process.

Content is checked against the pure model (same config, model functions called directly) and against
invariants (forward kinematics of the received joints, power = |F cdot| of the received cylinder state,
energy = integral of the received power), names and frames against the contract. Bad messages must be
rejected with a logged error naming the field while the node keeps working: a valid message processed
afterwards gives exactly one more output. Every node must exit 0 on SIGINT.
"""
from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg
from conftest import DEADLINE_S, stop_all_cleanly, wait_for, wait_for_log
from scipy.integrate import cumulative_trapezoid

from excavator_ros.cli.graph import NODE_EXECUTABLES
from excavator_ros.model import conditions, cylinders, kinematics, pipeline, trajectories
from excavator_ros.nodes import common
from excavator_ros.nodes.common import SIMULATOR_STREAMS

pytestmark = pytest.mark.ros


def _x_axis_xz(quaternion: np.ndarray) -> np.ndarray:
    """Where a pose's x axis points in the x-z plane (rotation of [1, 0, 0] by quaternions [x, y, z, w])."""
    x, y, z, w = quaternion.T
    return np.column_stack((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * z - w * y)))


def _stamps(messages) -> np.ndarray:
    return np.array([common.seconds(m.header.stamp) for m in messages])


def _stack(messages, field: str) -> np.ndarray:
    return np.array([list(getattr(m, field)) for m in messages], dtype=np.float64)


def _cylinder_trajectory(arm, motion) -> object:
    return common.joint_trajectory_message(arm.cylinder_names, motion.t, TimeMsg(), positions=motion.c,
                                           velocities=motion.cd, accelerations=motion.cdd)


# ------------------------------------------------------------------------------------------ --help
@pytest.mark.parametrize("name", NODE_EXECUTABLES)
def test_console_script_help_prints_usage_and_parameters(name):
    script = Path(sys.executable).with_name(name)
    done = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=DEADLINE_S)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: {name}")
    module = __import__(f"excavator_ros.nodes.{name}", fromlist=["PARAMS"])
    for param in module.PARAMS:
        assert f"  {param.name} (default" in done.stdout


# ---------------------------------------------------------------------------- trajectory_generator
def test_trajectory_generator_latches_the_paper_path(graph, probe, arm):
    duration, rate = 2.0, 50.0
    graph.start("trajectory_generator", {"profile": "deep", "duration": duration, "sample_rate_hz": rate})
    wait_for_log(graph, "trajectory_generator", "published deep path")
    paths = probe.subscribe("bucket_tip_path")           # a late joiner: published before we subscribed
    msg = wait_for(graph, lambda: paths and paths[0], "bucket_tip_path")
    expected = trajectories.paper_path(arm.cfg, "deep", duration, rate)
    assert msg.header.frame_id == "base_link"
    xyz = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in msg.poses])
    quat = np.array([(p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w)
                     for p in msg.poses])
    np.testing.assert_allclose(_stamps(msg.poses), expected.t, atol=1e-9)
    np.testing.assert_allclose(xyz[:, [0, 2]], expected.xz, atol=1e-12)
    assert np.all(xyz[:, 1] == 0.0)
    np.testing.assert_allclose(_x_axis_xz(quat), np.column_stack((np.cos(expected.phi), np.sin(expected.phi))),
                               atol=1e-12)
    stop_all_cleanly(graph)


def test_trajectory_generator_bad_parameter_is_one_line_and_exit_1(graph):
    node = graph.start("trajectory_generator", {"profile": "bogus"})
    assert node.popen.wait(timeout=DEADLINE_S) == 1
    log = node.log_path.read_text()
    assert "parameter profile = 'bogus': must be one of" in log
    assert "Traceback" not in log
    assert graph.stop() == {"trajectory_generator": 1}


# --------------------------------------------------------------------------------------- ik_solver
def _bad_paths(arm, good) -> list[tuple[object, str]]:
    """(message, text its rejection must contain) for each kind of bad bucket_tip_path."""
    cases = []
    nan = copy.deepcopy(good)
    nan.poses[3].pose.position.x = float("nan")
    cases.append((nan, "bucket_tip_path.poses[3].pose.position"))
    frame = copy.deepcopy(good)
    frame.header.frame_id = "map"
    cases.append((frame, "bucket_tip_path.header.frame_id = 'map'"))
    backwards = copy.deepcopy(good)
    backwards.poses[5].header.stamp = backwards.poses[4].header.stamp
    cases.append((backwards, "t[5]"))
    twisted = copy.deepcopy(good)
    twisted.poses[2].pose.orientation.x, twisted.poses[2].pose.orientation.w = 0.6, 0.8
    cases.append((twisted, "poses[2].orientation"))
    far = copy.deepcopy(good)
    far.poses[7].pose.position.x += 10.0 * float(np.sum(arm.lengths))
    cases.append((far, "point 7"))
    return cases


def test_ik_solver_converts_a_foreign_path_and_rejects_bad_ones(graph, probe, arm):
    graph.start("ik_solver")
    trajectories_out = probe.subscribe("cylinder_trajectory")
    path = trajectories.paper_path(arm.cfg, "medium", 2.0, 50.0)
    good = common.path_message(path, TimeMsg(sec=41, nanosec=5))
    probe.publish("bucket_tip_path", good)             # the test is the foreign publisher
    msg = wait_for(graph, lambda: trajectories_out and trajectories_out[0], "cylinder_trajectory")
    assert list(msg.joint_names) == list(arm.cylinder_names)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (41, 5)    # the path's stamp: no clock read
    data = common.trajectory_arrays("cylinder_trajectory", msg, arm.cylinder_names,
                                    ("positions", "velocities", "accelerations"))
    motion = conditions.displacement(arm, path)
    np.testing.assert_allclose(data["t"], motion.t - motion.t[0], atol=1e-9)
    for field, value in (("positions", motion.c), ("velocities", motion.cd), ("accelerations", motion.cdd)):
        # stamps cross the wire rounded to 1 ns: the spline derivatives move by ~1e-12
        np.testing.assert_allclose(data[field], value, rtol=1e-9, atol=1e-9)
    # invariant: the lengths put the tip back on the commanded path
    tip = kinematics.tip_position(arm, cylinders.joints_from_lengths(arm, data["positions"]))
    np.testing.assert_allclose(tip, path.xz, atol=1e-8)

    for k, (bad, text) in enumerate(_bad_paths(arm, good), start=1):
        probe.publish("bucket_tip_path", bad)
        line = wait_for_log(graph, "ik_solver", "bucket_tip_path rejected", count=k)[-1]
        assert text in line, line
    shallow = trajectories.paper_path(arm.cfg, "shallow", 2.0, 50.0)
    probe.publish("bucket_tip_path", common.path_message(shallow, TimeMsg()))
    wait_for(graph, lambda: len(trajectories_out) >= 2, "the cylinder_trajectory of the valid path")
    assert len(trajectories_out) == 2                  # nothing was published for a rejected path
    second = common.trajectory_arrays("cylinder_trajectory", trajectories_out[1], arm.cylinder_names, ("positions",))
    np.testing.assert_allclose(second["positions"], conditions.displacement(arm, shallow).c, rtol=1e-9, atol=1e-9)
    stop_all_cleanly(graph)


# --------------------------------------------------------------------------------------- simulator
def _bad_trajectories(arm, good) -> list[tuple[object, str]]:
    cases = []
    nan = copy.deepcopy(good)
    nan.points[2].positions[1] = float("nan")
    cases.append((nan, "cylinder_trajectory.points[2].positions[1] = nan: must be finite"))
    duplicated = copy.deepcopy(good)
    duplicated.joint_names[2] = duplicated.joint_names[0]
    cases.append((duplicated, "duplicated name"))
    unknown = copy.deepcopy(good)
    unknown.joint_names[1] = "arm_cylinder"
    cases.append((unknown, "'arm_cylinder': unknown name"))
    short = copy.deepcopy(good)
    short.points[1].velocities = short.points[1].velocities[:2]
    cases.append((short, "points[1].velocities: 2 values for 3 joint names"))
    backwards = copy.deepcopy(good)
    backwards.points[4].time_from_start = backwards.points[3].time_from_start
    cases.append((backwards, "time_from_start[4]"))
    too_long = copy.deepcopy(good)
    too_long.points[6].positions[0] = arm.cylinder_specs[0].max_length_m + 0.5
    cases.append((too_long, "point 6: stroke"))
    return cases


def _wait_delivered(graph, streams: dict, published: dict) -> None:
    """Wait until the probe holds as many messages per stream as run_status says were published: run_status
    is another topic, so it can arrive before the last samples (a reliable writer repairs a sample lost by
    the transport after its next heartbeat). The tests then assert the counts are exactly equal."""
    wait_for(graph, lambda: all(len(streams[t]) >= published[t] for t in streams), "every published sample")


def test_simulator_streams_the_mixed_condition(graph, probe_factory, arm):
    rate = 50.0
    graph.start("simulator", {"state_rate_hz": rate, "real_time_factor": 0.0, "wait_for_subscribers": 1})
    probe = probe_factory()
    streams = {topic: probe.subscribe(topic) for topic in SIMULATOR_STREAMS}
    probe.subscribe("run_status")
    assert wait_for(graph, lambda: probe.status("run_status"), "run_status")["state"] == "idle"
    path = trajectories.paper_path(arm.cfg, "medium", 2.0, rate)        # at the state rate: no resampling
    motion = conditions.displacement(arm, path)
    good = _cylinder_trajectory(arm, motion)
    probe.publish("cylinder_trajectory", good)
    done = wait_for(graph, lambda: (s := probe.status("run_status")) and s["state"] == "complete" and s, "run 1")
    n = motion.t.size
    assert done["run"] == 1 and done["samples"] == n
    _wait_delivered(graph, streams, done["published"])        # run_status may overtake the last samples
    for topic, messages in streams.items():
        assert len(messages) == done["published"][topic] == n, topic
    expected = pipeline.mixed_from_cylinders(arm, motion.t, motion.c, motion.cd, motion.cdd)

    clock = np.array([common.seconds(m.clock) for m in streams["/clock"]])
    np.testing.assert_allclose(clock, motion.t, atol=1e-9)
    for topic in SIMULATOR_STREAMS[1:]:
        np.testing.assert_array_equal(_stamps(streams[topic]), clock)

    joints, cyl, power = streams["joint_states"], streams["cylinder_states"], streams["cylinder_power"]
    assert list(joints[0].name) == list(arm.joint_names)
    assert list(cyl[0].name) == list(arm.cylinder_names)
    assert list(power[0].name) == [*arm.cylinder_names, common.POWER_TOTAL]
    q = _stack(joints, "position")
    np.testing.assert_allclose(q, expected.q, atol=1e-12)
    np.testing.assert_allclose(_stack(joints, "effort"), expected.tau, rtol=1e-9, atol=1e-6)
    force, rate_c = _stack(cyl, "effort"), _stack(cyl, "velocity")
    np.testing.assert_allclose(_stack(cyl, "position"), motion.c, atol=1e-12)
    np.testing.assert_allclose(force, expected.cylinder_force, rtol=1e-9, atol=1e-6)
    # second formulation from the received streams: power = |F cdot| (eq. 5), total = sum (eq. 6), energy
    watts, joules = _stack(power, "effort"), _stack(power, "position")
    np.testing.assert_allclose(watts[:, :3], np.abs(force * rate_c), rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(watts[:, 3], watts[:, :3].sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(joules[:, 3], cumulative_trapezoid(watts[:, 3], clock, initial=0.0),
                               rtol=1e-9, atol=1e-6)

    tip = streams["bucket_tip"]
    assert {m.header.frame_id for m in tip} == {"base_link"}
    xyz = np.array([(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in tip])
    quat = np.array([(m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w)
                     for m in tip])
    np.testing.assert_allclose(xyz[:, [0, 2]], kinematics.tip_position(arm, q), atol=1e-12)
    np.testing.assert_allclose(xyz[:, [0, 2]], path.xz, atol=1e-8)               # on the commanded path
    phi = q.sum(axis=1)
    np.testing.assert_allclose(_x_axis_xz(quat), np.column_stack((np.cos(phi), np.sin(phi))), atol=1e-12)

    wrench = {t: (np.array([(m.wrench.force.x, m.wrench.force.y, m.wrench.force.z) for m in streams[t]]),
                  np.array([(m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z) for m in streams[t]]))
              for t in ("digging_force", "bucket_load", "pin_forces/a", "pin_forces/b", "pin_forces/c")}
    np.testing.assert_allclose(wrench["digging_force"][0][:, [0, 2]], expected.digging_force_xz, rtol=1e-12)
    weight = wrench["bucket_load"][0] - wrench["digging_force"][0]             # material weight: straight down
    np.testing.assert_allclose(weight[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(-weight[:, 2], arm.cfg.gravity_m_s2 * expected.payload_mass, rtol=1e-9, atol=1e-9)
    rotation = kinematics.transforms(arm, q)[..., :3, :3]
    for body, (pin, topic) in enumerate(zip("ABC", ("pin_forces/a", "pin_forces/b", "pin_forces/c"))):
        assert {m.header.frame_id for m in streams[topic]} == {arm.link_names[body]}
        f_base = np.einsum("nij,nj->ni", rotation[:, body], wrench[topic][0])
        m_base = np.einsum("nij,nj->ni", rotation[:, body], wrench[topic][1])
        np.testing.assert_allclose(np.hstack((f_base, m_base)), expected.pin_force[pin], rtol=1e-9, atol=1e-3)

    description = probe.subscribe("robot_description")                           # late joiner
    assert wait_for(graph, lambda: description and description[0], "robot_description").data == arm.urdf_text

    for k, (bad, text) in enumerate(_bad_trajectories(arm, good), start=1):
        probe.publish("cylinder_trajectory", bad)
        status = wait_for(graph, lambda: (s := probe.status("run_status"))["rejected"] >= k and s, f"rejection {k}")
        assert status["state"] == "error" and text in status["error"], (text, status)
        assert status["run"] == 1
    probe.publish("cylinder_trajectory", good)
    second = wait_for(graph, lambda: (s := probe.status("run_status"))["run"] == 2 and s["state"] == "complete"
                      and s, "run 2")
    assert "error" not in second
    _wait_delivered(graph, streams, second["published"])
    clock = np.array([common.seconds(m.clock) for m in streams["/clock"]])
    assert clock.size == 2 * n
    np.testing.assert_allclose(clock[n:] - clock[n - 1], motion.t + 1.0 / rate, atol=1e-9)  # sim time goes on
    stop_all_cleanly(graph)


def test_simulator_clock_rate_thins_clock_only(graph, probe_factory, arm):
    """clock_rate_hz below the state rate: /clock on the first sample of each clock period and the last,
    every state topic on every sample, run_status ``published`` counting each topic."""
    rate, clock_rate = 400.0, 50.0
    graph.start("simulator", {"state_rate_hz": rate, "clock_rate_hz": clock_rate, "real_time_factor": 0.0,
                              "wait_for_subscribers": 1})
    probe = probe_factory()
    streams = {topic: probe.subscribe(topic) for topic in SIMULATOR_STREAMS}
    probe.subscribe("run_status")
    wait_for(graph, lambda: probe.status("run_status"), "run_status")
    motion = conditions.displacement(arm, trajectories.paper_path(arm.cfg, "medium", 0.6, rate))
    probe.publish("cylinder_trajectory", _cylinder_trajectory(arm, motion))
    done = wait_for(graph, lambda: (s := probe.status("run_status")) and s["state"] == "complete" and s, "run")
    mask = common.clock_samples(motion.t, clock_rate)
    assert 0 < mask.sum() < motion.t.size
    _wait_delivered(graph, streams, done["published"])
    assert len(streams["/clock"]) == done["published"]["/clock"] == mask.sum()
    clock = np.array([common.seconds(m.clock) for m in streams["/clock"]])
    np.testing.assert_allclose(clock, motion.t[mask], atol=1e-9)
    for topic in SIMULATOR_STREAMS[1:]:
        assert len(streams[topic]) == done["published"][topic] == motion.t.size, topic
        np.testing.assert_allclose(_stamps(streams[topic]), motion.t, atol=1e-9)
    stop_all_cleanly(graph)


def test_simulator_force_condition_follows_the_model(graph, probe, arm):
    rate = 50.0
    reference = pipeline.run_dig(arm, "medium", 1.0, rate_hz=rate)
    graph.start("simulator", {"condition": "force", "state_rate_hz": rate, "physics_rate_hz": rate,
                              "real_time_factor": 0.0, "wait_for_subscribers": 1})
    streams = {topic: probe.subscribe(topic) for topic in SIMULATOR_STREAMS}   # wait_for_subscribers: all
    joints = streams["joint_states"]
    probe.subscribe("run_status")
    command = common.force_command_message(arm.cylinder_names, reference.t, reference.cylinder_force,
                                           reference.c[0], reference.cd[0])
    probe.publish("force_command", command)
    status = wait_for(graph, lambda: (s := probe.status("run_status")) and s["state"] in ("complete", "error") and s,
                      "force run")
    assert status["state"] == "complete", status
    _wait_delivered(graph, streams, status["published"])
    # the model's own force condition, same step (dt = the output interval): identical integration
    forced = conditions.force(arm, reference.t, reference.cylinder_force, reference.q[0], reference.qd[0],
                              conditions.SoilCoupledLoad(arm), dt=1.0 / rate)
    np.testing.assert_allclose(_stack(joints, "position"), forced.q, atol=1e-9)
    stop_all_cleanly(graph)
