"""The contract's topic table and message conventions, without rclpy (docs/architecture.md, docs/topics.md).

Shared by the nodes (:mod:`excavator_ros.nodes.common` re-exports everything here and adds the rclpy QoS
profiles), the bag recorder, the bench and the report -- which must run where rclpy is not importable, so
nothing here imports rclpy (message classes are imported lazily, by :attr:`TopicSpec.msg_class`).

Topics are relative names, so ``--ros-args -r __ns:=/ex1`` moves the whole graph; only ``/clock`` is
absolute. QoS: every topic is reliable (never best effort); latched topics are ``transient_local`` depth
1 (probe them with transient_local subscriptions); streams are ``keep_all``, so a slow subscriber
back-pressures the publisher instead of losing samples.

Poses carry the bucket angle ``phi = theta1 + theta2 + theta3`` as a rotation by ``phi`` about
``(0, -1, 0)`` (contract, "Conventions"): quaternion ``[x, y, z, w] = [0, -sin(phi/2), 0, cos(phi/2)]``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from importlib import import_module

import numpy as np

from excavator_ros.io.bags import qos_profile as bag_qos_profile
from excavator_ros.model.arm import PLANAR_TOLERANCE

#: |q| may differ from 1 by this much (float32 round trips of a foreign publisher), beyond: rejected.
QUATERNION_NORM_TOLERANCE = 1e-6


class MessageError(ValueError):
    """A received message that is rejected; the message names topic, field, index and value, e.g.
    ``cylinder_trajectory.points[3].positions[1] = nan: must be finite``."""


# ------------------------------------------------------------------------------------------------ QoS
@dataclass(frozen=True)
class QosPolicy:
    """QoS policies by name (as rclpy's and rosbags' enums spell them)."""

    history: str
    depth: int
    reliability: str
    durability: str


LATCHED = QosPolicy("KEEP_LAST", 1, "RELIABLE", "TRANSIENT_LOCAL")
STREAM = QosPolicy("KEEP_ALL", 1, "RELIABLE", "VOLATILE")


# --------------------------------------------------------------------------------------------- topics
@dataclass(frozen=True)
class TopicSpec:
    """One row of the contract's topic table."""

    name: str
    msgtype: str        # "sensor_msgs/msg/JointState"
    latched: bool

    @property
    def policy(self) -> QosPolicy:
        return LATCHED if self.latched else STREAM

    @cached_property
    def msg_class(self) -> type:
        """The generated ROS message class (imports its package on first use)."""
        package, _, name = self.msgtype.split("/")
        return getattr(import_module(f"{package}.msg"), name)

    @property
    def bag_qos(self):
        """The topic's QoS as a rosbags record (stored with the topic in a bag)."""
        p = self.policy
        return bag_qos_profile(p.history, p.depth, p.reliability, p.durability)


#: The state streams of the simulator other than /clock and the pin forces (what the report reads).
STATE_TOPICS = ("joint_states", "cylinder_states", "cylinder_power", "bucket_tip", "digging_force", "bucket_load")
#: Pin name -> topic of the wrench on the child body at that pin.
PIN_TOPICS = {"A": "pin_forces/a", "B": "pin_forces/b", "C": "pin_forces/c"}
#: The per-sample streams of the simulator (each sample publishes one message on each, /clock first).
SIMULATOR_STREAMS = ("/clock", *STATE_TOPICS, *PIN_TOPICS.values())
#: Name of the total channel of cylinder_power (after the cylinder names).
POWER_TOTAL = "total"

_TYPES = {
    "robot_description": "std_msgs/msg/String",
    "bucket_tip_path": "nav_msgs/msg/Path",
    "cylinder_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "force_command": "trajectory_msgs/msg/JointTrajectory",
    "/clock": "rosgraph_msgs/msg/Clock",
    "joint_states": "sensor_msgs/msg/JointState",
    "cylinder_states": "sensor_msgs/msg/JointState",
    "cylinder_power": "sensor_msgs/msg/JointState",
    "bucket_tip": "geometry_msgs/msg/PoseStamped",
    "digging_force": "geometry_msgs/msg/WrenchStamped",
    "bucket_load": "geometry_msgs/msg/WrenchStamped",
    **dict.fromkeys(PIN_TOPICS.values(), "geometry_msgs/msg/WrenchStamped"),
    "run_status": "std_msgs/msg/String",
    "recorder_status": "std_msgs/msg/String",
}
_LATCHED = frozenset({"robot_description", "bucket_tip_path", "cylinder_trajectory", "force_command",
                      "run_status", "recorder_status"})
TOPICS: dict[str, TopicSpec] = {name: TopicSpec(name, msgtype, name in _LATCHED) for name, msgtype in _TYPES.items()}
#: What bag_recorder records unless its ``topics`` parameter says otherwise.
RECORDED_BY_DEFAULT = ("robot_description", "bucket_tip_path", "cylinder_trajectory", "force_command",
                       "run_status", *SIMULATOR_STREAMS)


def clock_samples(t: np.ndarray, clock_rate_hz: float) -> np.ndarray:
    """Which samples of a run (sim times ``t``, increasing) also publish ``/clock``, as a bool mask.

    ``clock_rate_hz`` 0: every sample. Otherwise the first sample of each clock period (``1/clock_rate_hz``
    of sim time from the run's first sample) and the run's last sample, so the sim clock starts and ends
    exactly with the run and never steps by more than one clock period plus one state period. With
    ``clock_rate_hz`` >= the state rate this is every sample (as rosbag2's ``play --clock`` and Gazebo's
    ``publish_rate``, the /clock rate is a choice of its own: every use_sim_time node pays for each one).
    """
    t = np.asarray(t, dtype=np.float64)
    if clock_rate_hz <= 0.0 or t.size < 2:
        return np.ones(t.shape, dtype=bool)
    period_index = np.floor((t - t[0]) * clock_rate_hz + 1e-9)
    mask = np.empty(t.shape, dtype=bool)
    mask[0] = True
    mask[1:] = period_index[1:] > period_index[:-1]
    mask[-1] = True
    return mask


# ---------------------------------------------------------------------------------------- orientation
def pitch_quaternion(phi: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions [x, y, z, w] of a rotation by ``phi`` about (0, -1, 0)."""
    phi = np.asarray(phi, dtype=np.float64)
    q = np.zeros(phi.shape + (4,))
    q[..., 1] = -np.sin(phi / 2.0)
    q[..., 3] = np.cos(phi / 2.0)
    return q


def quaternion_pitch(q: np.ndarray, field: str) -> np.ndarray:
    """Bucket angle of (N, 4) quaternions [x, y, z, w]; MessageError naming ``field[i]`` if one is not a
    unit rotation about the y axis."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    first_bad(field, "orientation", q, np.all(np.isfinite(q), axis=1), "must be finite")
    first_bad(field, "orientation", q, np.abs(np.linalg.norm(q, axis=1) - 1.0) <= QUATERNION_NORM_TOLERANCE,
              "must be a unit quaternion")
    first_bad(field, "orientation", q, np.max(np.abs(q[:, [0, 2]]), axis=1) <= PLANAR_TOLERANCE,
              "must be a rotation about the y axis (the arm is planar)")
    return -2.0 * np.arctan2(q[:, 1], q[:, 3])


def first_bad(field: str, what: str, values: np.ndarray, ok: np.ndarray, problem: str) -> None:
    """MessageError ``field[i].what = values[i]: problem`` for the first ``i`` where ``ok`` is False."""
    bad = np.flatnonzero(~ok)
    if bad.size:
        i = bad[0]
        raise MessageError(f"{field}[{i}].{what} = {np.array2string(values[i], precision=6)}: {problem}")
