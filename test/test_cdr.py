"""Vectorised CDR rows (excavator_ros.io.cdr) and the simulator's pre-serialized stream (nodes.simulator.RunStream).

Cross-checks: every row equals rosbags' serialization of the same message built field by field, rclpy
deserializes the simulator's rows to the values of the model's result, and the /clock schedule
(topics.clock_samples) keeps the sim clock within one clock period of every sample.
"""
from __future__ import annotations

import numpy as np
import pytest

from excavator_ros.io import cdr
from excavator_ros.io.bags import TYPESTORE, cdr_leading_time_ns
from excavator_ros.io.topics import clock_samples

RNG = np.random.default_rng(7)


def _stamps(n: int) -> tuple[np.ndarray, np.ndarray]:
    ns = np.sort(RNG.integers(0, 4_000_000_000_000, n))
    return np.divmod(ns, 1_000_000_000)


def _message(msgtype: str, sec: int, nanosec: int, fixed: dict, values: dict) -> object:
    """The same message built field by field with rosbags types (the reference)."""
    msg = cdr.default_message(msgtype)
    stamp = msg.clock if msgtype == "rosgraph_msgs/msg/Clock" else msg.header.stamp
    stamp.sec, stamp.nanosec = int(sec), int(nanosec)
    for path, value in {**fixed, **values}.items():
        *parents, leaf = path.split(".")
        owner = msg
        for name in parents:
            owner = getattr(owner, name)
        setattr(owner, leaf, value)
    return msg


CASES = {
    "joint state": ("sensor_msgs/msg/JointState", {"name": ["boom_joint", "stick_joint", "bucket_joint"]},
                    {"position": 3, "velocity": 3, "effort": 3}),
    "joint state, empty velocity": ("sensor_msgs/msg/JointState", {"name": ["a", "bb", "ccc", "total"]},
                                    {"position": 4, "effort": 4}),
    "pose": ("geometry_msgs/msg/PoseStamped", {"header.frame_id": "base_link"},
             {"pose.position.x": 0, "pose.position.z": 0, "pose.orientation.y": 0, "pose.orientation.w": 0}),
    "wrench": ("geometry_msgs/msg/WrenchStamped", {"header.frame_id": "stick"},
               {f"wrench.{p}.{a}": 0 for p in ("force", "torque") for a in "xyz"}),
    "clock": ("rosgraph_msgs/msg/Clock", {}, {}),
}


@pytest.mark.parametrize("case", CASES)
def test_rows_equal_rosbags_serialization_of_each_message(case: str) -> None:
    msgtype, fixed, slots = CASES[case]
    n = 37
    sec, nanosec = _stamps(n)
    columns = {path: RNG.normal(0.0, 1e4, (n, width) if width else n) for path, width in slots.items()}
    layout = cdr.layout(msgtype, fixed, slots)
    rows = layout.rows(sec, nanosec, columns)
    assert rows.shape == (n, layout.size)
    for i in range(n):
        values = {path: (v[i].copy() if v.ndim == 2 else float(v[i])) for path, v in columns.items()}
        expected = bytes(TYPESTORE.serialize_cdr(_message(msgtype, sec[i], nanosec[i], fixed, values), msgtype))
        assert rows[i].tobytes() == expected, i
        assert cdr_leading_time_ns(rows[i].tobytes()) == sec[i] * 1_000_000_000 + nanosec[i]
    # refilling a used buffer in place gives the same bytes as fresh rows
    again = layout.blank(n + 3)
    layout.fill(again, sec[::-1], nanosec[::-1], {path: v[::-1] for path, v in columns.items()})
    assert layout.fill(again, sec, nanosec, columns) == n
    np.testing.assert_array_equal(again[:n], rows)


def test_rows_round_trip_through_the_deserializer() -> None:
    layout = cdr.layout("sensor_msgs/msg/JointState", {"name": ["x", "y"]}, {"position": 2, "effort": 2})
    position = np.array([[1.0, -2.0], [np.pi, 1e-300]])
    effort = np.array([[5e5, -0.0], [np.inf, -np.inf]])
    rows = layout.rows(np.array([0, 7]), np.array([1, 999_999_999]), {"position": position, "effort": effort})
    for i in range(2):
        msg = TYPESTORE.deserialize_cdr(rows[i].tobytes(), "sensor_msgs/msg/JointState")
        assert msg.name == ["x", "y"] and msg.velocity.size == 0
        np.testing.assert_array_equal(msg.position, position[i])
        np.testing.assert_array_equal(msg.effort, effort[i])


def test_bad_layouts_and_columns_are_refused() -> None:
    with pytest.raises(cdr.CdrLayoutError, match="does not start with a time stamp"):
        cdr.layout("std_msgs/msg/String", {}, {})
    layout = cdr.layout("geometry_msgs/msg/WrenchStamped", {}, {"wrench.force.x": 0})
    with pytest.raises(cdr.CdrLayoutError, match="do not match the slots"):
        layout.rows(np.zeros(2), np.zeros(2), {"wrench.force.y": np.zeros(2)})
    joint = cdr.layout("sensor_msgs/msg/JointState", {"name": ["a", "b"]}, {"position": 2})
    with pytest.raises(cdr.CdrLayoutError, match="3 columns for 2 values"):
        joint.rows(np.zeros(4), np.zeros(4), {"position": np.zeros((4, 3))})
    with pytest.raises(cdr.CdrLayoutError, match="cannot take 4 rows"):
        joint.fill(joint.blank(3), np.zeros(4), np.zeros(4), {"position": np.zeros((4, 2))})
    data = bytes(TYPESTORE.serialize_cdr(cdr.default_message("geometry_msgs/msg/WrenchStamped"),
                                         "geometry_msgs/msg/WrenchStamped"))
    with pytest.raises(cdr.CdrLayoutError, match="found no time"):
        cdr.RowLayout.from_template(data, {"wrench.force.x": cdr.sentinels(1)})
    twice = cdr.default_message("geometry_msgs/msg/WrenchStamped")
    twice.wrench.force.x = twice.wrench.force.y = float(cdr.sentinels(1)[0])
    data = bytes(TYPESTORE.serialize_cdr(twice, "geometry_msgs/msg/WrenchStamped"))
    with pytest.raises(cdr.CdrLayoutError, match="more than one time"):
        cdr.RowLayout.from_template(data, {"wrench.force.x": cdr.sentinels(1)})
    with pytest.raises(cdr.CdrLayoutError, match="not little-endian"):
        cdr.RowLayout.from_template(b"\x00\x00\x00\x00" + data[4:], {})


def test_sentinels_are_distinct_and_nonzero_bytes() -> None:
    marks = cdr.sentinels(64)
    patterns = {m.tobytes() for m in marks}
    assert len(patterns) == 64 and all(b"\x00" not in p for p in patterns)


@pytest.mark.parametrize("state_hz, clock_hz", [(1000.0, 100.0), (1000.0, 0.0), (100.0, 100.0), (50.0, 100.0),
                                                (1000.0, 30.0), (333.0, 100.0)])
def test_clock_schedule_bounds_the_sim_clock_step(state_hz: float, clock_hz: float) -> None:
    t = 12.5 + np.arange(0, 2001) / state_hz
    mask = clock_samples(t, clock_hz)
    assert mask[0] and mask[-1]
    ticks = t[mask]
    if clock_hz == 0.0 or clock_hz >= state_hz:
        assert mask.all()
    else:
        # one /clock per clock period (counted from the run's start), and the step between ticks never
        # exceeds one clock period plus one state period
        assert abs(mask.sum() - (np.floor((t[-1] - t[0]) * clock_hz + 1e-9) + 2)) <= 1
        assert np.diff(ticks).max() <= 1.0 / clock_hz + 1.0 / state_hz + 1e-12
    if state_hz == 1000.0 and clock_hz == 100.0:
        np.testing.assert_array_equal(np.flatnonzero(mask), np.r_[np.arange(0, 2001, 10)])


def test_simulator_rows_deserialize_to_the_result() -> None:
    """The simulator's pre-serialized stream (RunStream) against rclpy's deserializer and the model result."""
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message

    from excavator_ros.model import kinematics, pipeline
    from excavator_ros.model.arm import Arm
    from excavator_ros.model.config import load_config
    from excavator_ros.nodes.common import SIMULATOR_STREAMS, TOPICS
    from excavator_ros.nodes.simulator import CHUNK_SAMPLES, RunStream

    arm = Arm.from_config(load_config())
    result = pipeline.run_dig(arm, "medium", 1.5, rate_hz=1000.0)        # 1501 samples: two chunks
    assert result.t.size > CHUNK_SAMPLES
    stream = RunStream(arm, result, 3.0, clock_rate_hz=100.0)

    class Capture:
        def __init__(self) -> None:
            self.sent: list[bytes] = []

        def publish(self, data: bytes) -> None:
            assert isinstance(data, bytes)
            self.sent.append(data)

    publishers = {topic: Capture() for topic in SIMULATOR_STREAMS}
    clocked = [stream.publish(i, publishers) for i in range(stream.size)]
    np.testing.assert_array_equal(clocked, clock_samples(result.t, 100.0))
    assert len(publishers["/clock"].sent) == sum(clocked)
    n = result.t.size
    decoded = {topic: [deserialize_message(data, TOPICS[topic].msg_class) for data in pub.sent]
               for topic, pub in publishers.items()}
    t = 3.0 + result.t - result.t[0]
    for topic in SIMULATOR_STREAMS[1:]:
        assert len(decoded[topic]) == n
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in decoded[topic]])
        np.testing.assert_allclose(stamps, t, atol=1e-9)
    clock = np.array([m.clock.sec + m.clock.nanosec * 1e-9 for m in decoded["/clock"]])
    np.testing.assert_allclose(clock, t[np.asarray(clocked)], atol=1e-9)
    joints = decoded["joint_states"]
    assert list(joints[0].name) == list(arm.joint_names)
    np.testing.assert_array_equal(np.array([m.position for m in joints]), result.q)
    np.testing.assert_array_equal(np.array([m.effort for m in joints]), result.tau)
    cyl = decoded["cylinder_states"]
    np.testing.assert_array_equal(np.array([m.velocity for m in cyl]), result.cd)
    np.testing.assert_array_equal(np.array([m.effort for m in cyl]), result.cylinder_force)
    power = decoded["cylinder_power"]
    assert all(len(m.velocity) == 0 for m in power)
    np.testing.assert_array_equal(np.array([m.effort for m in power])[:, 3], result.total_power)
    np.testing.assert_array_equal(np.array([m.position for m in power])[:, 3], result.energy)
    tip = np.array([(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in decoded["bucket_tip"]])
    np.testing.assert_array_equal(tip[:, [0, 2]], result.tip_xz)
    assert not tip[:, 1].any() and {m.header.frame_id for m in decoded["bucket_tip"]} == {"base_link"}
    load = np.array([(m.wrench.force.x, m.wrench.force.z) for m in decoded["bucket_load"]])
    np.testing.assert_array_equal(load, result.bucket_load_xz)
    rotation = kinematics.transforms(arm, result.q)[..., :3, :3]
    for body, (pin, topic) in enumerate(zip("ABC", ("pin_forces/a", "pin_forces/b", "pin_forces/c"))):
        msgs = decoded[topic]
        assert {m.header.frame_id for m in msgs} == {arm.link_names[body]}
        force = np.array([(m.wrench.force.x, m.wrench.force.y, m.wrench.force.z) for m in msgs])
        np.testing.assert_allclose(np.einsum("nij,nj->ni", rotation[:, body], force), result.pin_force[pin][:, :3],
                                   rtol=1e-12, atol=1e-6)
