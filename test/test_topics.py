"""The rclpy-free topic table (excavator_ros.io.topics): importable without rclpy, one table for the nodes and
the report, and the bucket-angle pose convention (contract, "Conventions")."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from excavator_ros.io import topics
from excavator_ros.io.topics import MessageError, pitch_quaternion, quaternion_pitch

#: Run in a fresh interpreter where importing rclpy (or any ROS message package) fails.
WITHOUT_ROS = """
import sys
class NoRos:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] == 'rclpy' or name.split('.')[0].endswith('_msgs'):
            raise ImportError('ROS is not importable here: ' + name)
sys.meta_path.insert(0, NoRos())
from excavator_ros.io import topics
from excavator_ros.cli import report
assert 'rclpy' not in sys.modules
print(sorted(report.TOPIC_TYPES.items()) == sorted((n, topics.TOPICS[n].msgtype) for n in report.TOPIC_TYPES))
"""


def test_topic_table_and_report_import_without_rclpy() -> None:
    proc = subprocess.run([sys.executable, "-c", WITHOUT_ROS], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "True"


def test_streams_are_unlatched_rows_of_the_table() -> None:
    assert topics.SIMULATOR_STREAMS[0] == "/clock"
    assert set(topics.STATE_TOPICS) | set(topics.PIN_TOPICS.values()) <= set(topics.SIMULATOR_STREAMS)
    for name in topics.SIMULATOR_STREAMS:
        spec = topics.TOPICS[name]
        assert not spec.latched and spec.policy.history == "KEEP_ALL" and spec.policy.reliability == "RELIABLE"
    for name in set(topics.TOPICS) - set(topics.SIMULATOR_STREAMS):
        assert topics.TOPICS[name].policy.durability == "TRANSIENT_LOCAL", name
    assert set(topics.RECORDED_BY_DEFAULT) <= set(topics.TOPICS)


def test_nodes_re_export_the_same_table() -> None:
    common = pytest.importorskip("excavator_ros.nodes.common")
    assert {n: (s.msgtype, s.latched) for n, s in common.TOPICS.items()} == \
        {n: (s.msgtype, s.latched) for n, s in topics.TOPICS.items()}
    for spec in common.TOPICS.values():
        assert spec.qos.durability.name == spec.policy.durability
        assert spec.qos.reliability.name == spec.policy.reliability
        assert spec.qos.history.name == spec.policy.history


def test_pitch_quaternion_round_trip_and_rotation() -> None:
    phi = np.linspace(-3.0, 3.0, 61)
    q = pitch_quaternion(phi)
    np.testing.assert_allclose(quaternion_pitch(q, "poses"), phi, rtol=0.0, atol=1e-12)
    # rotating base_link x by the quaternion gives the bucket x axis (cos phi, 0, sin phi): x toward z
    x, y, z, w = q.T
    rotated_x = np.column_stack((1 - 2 * (y**2 + z**2), 2 * (x * y + z * w), 2 * (x * z - y * w)))
    np.testing.assert_allclose(rotated_x, np.column_stack((np.cos(phi), np.zeros_like(phi), np.sin(phi))),
                               atol=1e-12)


@pytest.mark.parametrize("bad, problem", [([0.0, 0.0, 0.0, 2.0], "unit quaternion"),
                                           ([0.6, 0.0, 0.0, 0.8], "about the y axis"),
                                           ([0.0, np.nan, 0.0, 1.0], "finite")])
def test_bad_quaternion_is_named(bad, problem) -> None:
    good = pitch_quaternion(np.array([0.1, 0.2]))
    with pytest.raises(MessageError, match=rf"poses\[2\]\.orientation = .*{problem}"):
        quaternion_pitch(np.vstack((good, bad)), "poses")
