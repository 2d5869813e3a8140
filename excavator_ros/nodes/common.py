"""What every excavator_ros node shares: topic table and QoS, parameters, message builders and
validators, the executor and the ``main()`` shape.

The topic table, the pose convention (bucket angle as a rotation about ``(0, -1, 0)``) and
:class:`MessageError` live in the rclpy-free :mod:`excavator_ros.io.topics` and are re-exported here;
this module adds the rclpy QoS profiles (:attr:`TopicSpec.qos`). Every publisher is reliable (never best
effort); latched topics are ``transient_local`` depth 1 and must be probed with transient_local
subscriptions; streams are ``keep_all`` so a slow subscriber back-pressures the publisher instead of
losing samples.

Validators turn a received message into float64 arrays or raise :class:`MessageError` (a ValueError) whose
message names the topic, the field and the offending index/value, e.g.
``cylinder_trajectory.points[3].positions[1] = nan: must be finite``. The nodes log it, drop the message
and keep their last valid state.
"""
from __future__ import annotations

import argparse
import faulthandler
import gc
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import rclpy
import yaml
from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time as TimeMsg
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from excavator_ros.io import topics
from excavator_ros.io.topics import (  # noqa: F401  (re-exported: the nodes' and tests' names)
    PIN_TOPICS,
    POWER_TOTAL,
    QUATERNION_NORM_TOLERANCE,
    RECORDED_BY_DEFAULT,
    SIMULATOR_STREAMS,
    STATE_TOPICS,
    MessageError,
    clock_samples,
    first_bad,
    pitch_quaternion,
    quaternion_pitch,
)
from excavator_ros.model import config as model_config
from excavator_ros.model import heap
from excavator_ros.model.arm import PLANAR_TOLERANCE, Arm
from excavator_ros.model.trajectories import TipPath, check_samples

BASE_FRAME = "base_link"
#: Longest wait (s) of one executor turn: how late SIGINT is noticed (see :func:`spin`).
SPIN_WAKE_S = 0.1


def ros_qos(policy: topics.QosPolicy) -> QoSProfile:
    """The rclpy QoSProfile of a :class:`excavator_ros.io.topics.QosPolicy`."""
    return QoSProfile(depth=policy.depth, history=HistoryPolicy[policy.history],
                      reliability=ReliabilityPolicy[policy.reliability],
                      durability=DurabilityPolicy[policy.durability])


LATCHED_QOS = ros_qos(topics.LATCHED)
STREAM_QOS = ros_qos(topics.STREAM)


class SetupError(ValueError):
    """A node cannot start (bad parameter, unreadable file); logged as one line, exit code 1."""


@dataclass(frozen=True)
class TopicSpec(topics.TopicSpec):
    """A row of the topic table with its rclpy QoS profile."""

    @property
    def qos(self) -> QoSProfile:
        return LATCHED_QOS if self.latched else STREAM_QOS


TOPICS: dict[str, TopicSpec] = {name: TopicSpec(s.name, s.msgtype, s.latched) for name, s in topics.TOPICS.items()}


# --------------------------------------------------------------------------------------- parameters
NODES_CONFIG_ENV = "EXCAVATOR_ROS_NODES_CONFIG"


def nodes_config_path():
    """Where config/nodes.yaml is: $EXCAVATOR_ROS_NODES_CONFIG, ament share, sys.prefix share, source tree
    (the search of config/excavator.yaml)."""
    return model_config.find_data_file(NODES_CONFIG_ENV, "config", "nodes.yaml")


def node_defaults(node_name: str) -> dict[str, object]:
    """The ``ros__parameters`` of ``/**/<node_name>`` in config/nodes.yaml: the parameter defaults."""
    data = yaml.safe_load(nodes_config_path().read_text(encoding="utf-8"))
    return dict(data[f"/**/{node_name}"]["ros__parameters"])


@dataclass(frozen=True)
class Param:
    """A node parameter: default (its type is the parameter type), description, optional range/choices."""

    name: str
    default: object
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] = ()

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" One of: {', '.join(map(repr, self.choices))}." if self.choices else "")
        desc = ParameterDescriptor(name=self.name, description=text, read_only=True)
        if self.range is not None and isinstance(self.default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(self.range[0]),
                                                            to_value=float(self.range[1]), step=0.0)]
        elif self.range is not None and isinstance(self.default, int):
            desc.integer_range = [IntegerRange(from_value=int(self.range[0]), to_value=int(self.range[1]), step=1)]
        return desc


def model_params(defaults: dict[str, object], urdf_file: bool = True) -> tuple[Param, ...]:
    """The parameters naming a node's model files: ``config_file`` (and ``urdf_file``), defaults from
    ``defaults`` (the node's section of config/nodes.yaml)."""
    params = (Param("config_file", defaults["config_file"], "excavator.yaml to use; empty: the installed one."),)
    if urdf_file:
        params += (Param("urdf_file", defaults["urdf_file"], "URDF file of the rigid bodies; empty: generated "
                         "from the config."),)
    return params


def declare(node: Node, params: Sequence[Param]) -> dict[str, object]:
    """Declare ``params`` (read-only, with descriptors) and return their values; SetupError when a value
    is out of its range or not one of its choices."""
    values = {}
    for p in params:
        try:
            values[p.name] = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except Exception as exc:   # rclpy raises InvalidParameterValueException / type errors
            raise SetupError(f"parameter {p.name}: {' '.join(str(exc).split())}") from None
        if p.choices and values[p.name] not in p.choices:
            raise SetupError(f"parameter {p.name} = {values[p.name]!r}: must be one of "
                             f"{', '.join(map(repr, p.choices))}")
        if isinstance(values[p.name], float) and not math.isfinite(values[p.name]):
            raise SetupError(f"parameter {p.name} = {values[p.name]}: must be finite")
    return values


# ------------------------------------------------------------------------------------------ time
def time_msg(t: float) -> TimeMsg:
    """builtin_interfaces/Time of ``t`` seconds (t >= 0), rounded to the nanosecond."""
    ns = int(round(t * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def duration_msg(t: float) -> DurationMsg:
    ns = int(round(t * 1e9))
    return DurationMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def split_ns(t: np.ndarray) -> tuple[list[int], list[int]]:
    """Seconds array -> (sec list, nanosec list), vectorised, for filling many stamps."""
    ns = np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)
    return (ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist()


def seconds(stamp: TimeMsg | DurationMsg) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def wait_until(deadline: float, stop: threading.Event, spin_s: float) -> bool:
    """Wait until ``time.perf_counter()`` reaches ``deadline``: sleep (``stop.wait``, so an abort is seen at
    once) until ``spin_s`` before it, then busy-wait the rest (a sleep wakes up late by up to the
    scheduler's latency; the busy-wait does not). True if ``stop`` was set instead."""
    sleep_s = deadline - spin_s - time.perf_counter()
    if sleep_s > 0.0 and stop.wait(sleep_s):
        return True
    while time.perf_counter() < deadline:
        pass
    return stop.is_set()


# ------------------------------------------------------------------------------------- validators
def name_order(field: str, names: Sequence[str], expected: Sequence[str]) -> np.ndarray:
    """Index array putting values given in ``names`` order into ``expected`` order; MessageError on a
    duplicated, unknown or missing name."""
    names = list(names)
    for i, name in enumerate(names):
        if name in names[:i]:
            raise MessageError(f"{field}[{i}] = {name!r}: duplicated name")
        if name not in expected:
            raise MessageError(f"{field}[{i}] = {name!r}: unknown name (expected {', '.join(expected)})")
    missing = [n for n in expected if n not in names]
    if missing:
        raise MessageError(f"{field} = {names}: missing {', '.join(missing)}")
    return np.array([names.index(n) for n in expected])


def check_increasing(field: str, t: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise MessageError(f"{field}[{i}] = {t[i]} s: must be greater than [{i - 1}] = {t[i - 1]} s")


def trajectory_arrays(topic: str, msg, expected_names: Sequence[str], required: Sequence[str],
                      first_point_only: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """A JointTrajectory as ``{"t": (N,), field: (N, n) ...}`` float64 arrays in ``expected_names`` order.

    ``required`` fields (positions, velocities, accelerations, effort) must have one value per joint name
    at every point; ``first_point_only`` fields are required at point 0 only (returned as (n,)).
    """
    order = name_order(f"{topic}.joint_names", msg.joint_names, expected_names)
    points = msg.points
    if len(points) < 2:
        raise MessageError(f"{topic}.points: {len(points)} points: a trajectory needs at least 2")
    t = np.array([seconds(p.time_from_start) for p in points], dtype=np.float64)
    check_increasing(f"{topic}.points.time_from_start", t)
    out = {"t": t}
    for name in required:
        out[name] = _point_field(topic, points, name, len(order))[:, order]
    for name in first_point_only:
        out[name] = _point_field(topic, points[:1], name, len(order))[0, order]
    return out


def _point_field(topic: str, points, name: str, width: int) -> np.ndarray:
    lengths = np.array([len(getattr(p, name)) for p in points])
    bad = np.flatnonzero(lengths != width)
    if bad.size:
        i = bad[0]
        raise MessageError(f"{topic}.points[{i}].{name}: {lengths[i]} values for {width} joint names")
    values = np.array([getattr(p, name) for p in points], dtype=np.float64).reshape(len(points), width)
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        i, j = bad[0]
        raise MessageError(f"{topic}.points[{i}].{name}[{j}] = {values[i, j]}: must be finite")
    return values


def path_to_tip_path(topic: str, msg) -> TipPath:
    """A nav_msgs/Path in base_link (pose stamps = time from start) as a TipPath; MessageError naming the
    field when a frame, time, position or orientation is unusable."""
    if msg.header.frame_id != BASE_FRAME:
        raise MessageError(f"{topic}.header.frame_id = {msg.header.frame_id!r}: must be {BASE_FRAME!r}")
    poses = msg.poses
    frames = [p.header.frame_id for p in poses]
    for i, frame in enumerate(frames):
        if frame not in ("", BASE_FRAME):
            raise MessageError(f"{topic}.poses[{i}].header.frame_id = {frame!r}: must be {BASE_FRAME!r} or empty")
    t = np.array([seconds(p.header.stamp) for p in poses], dtype=np.float64)
    xyz = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses],
                   dtype=np.float64).reshape(-1, 3)
    quat = np.array([(p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w)
                     for p in poses], dtype=np.float64).reshape(-1, 4)
    first_bad(f"{topic}.poses", "pose.position", xyz, np.all(np.isfinite(xyz), axis=1), "must be finite")
    first_bad(f"{topic}.poses", "pose.position", xyz, np.abs(xyz[:, 1]) <= PLANAR_TOLERANCE,
               "y must be 0 (the arm moves in the x-z plane)")
    phi = quaternion_pitch(quat, f"{topic}.poses")
    xz = xyz[:, [0, 2]]
    try:
        check_samples(f"{topic}.poses (header.stamp, position, orientation)", t, xz, phi)
    except ValueError as exc:
        raise MessageError(str(exc)) from None
    return TipPath(t, xz, phi, name=topic)


def final_log(node: Node, text: str) -> None:
    """Log from ``destroy_node`` once the context may be shut down (rosout is gone then: stderr only)."""
    if node.context.ok():
        node.get_logger().info(text)
    else:
        print(f"[INFO] [{node.get_name()}]: {text}", file=sys.stderr, flush=True)


def load_cfg(config_file: str) -> model_config.ExcavatorConfig:
    """The configuration of a node's ``config_file`` parameter (empty: the installed one)."""
    try:
        return model_config.load_config(config_file or None)
    except (ValueError, OSError) as exc:
        raise SetupError(f"parameter config_file = {config_file!r}: {' '.join(str(exc).split())}") from None


def load_arm(config_file: str, urdf_file: str = "", robot_description: str = "") -> Arm:
    """The Arm of a node from its parameters (empty: the installed config / URDF generated from it);
    SetupError naming the parameter when a file or its content is unusable."""
    if urdf_file and robot_description:
        raise SetupError("parameters urdf_file and robot_description: give one of them, not both")
    cfg = load_cfg(config_file)
    name, value = ("urdf_file", urdf_file) if urdf_file else ("robot_description", robot_description)
    try:
        return Arm.from_urdf(value, cfg) if value else Arm.from_config(cfg)
    except (ValueError, OSError) as exc:
        shown = value if name == "urdf_file" else f"<{len(value)} characters>"
        raise SetupError(f"parameter {name} = {shown!r}: {' '.join(str(exc).split())}") from None


def json_status(**fields: object) -> str:
    """A status String payload: compact JSON with sorted keys."""
    return json.dumps(fields, sort_keys=True, separators=(",", ":"))


# ----------------------------------------------------------------------------------- builders
def path_message(tip_path: TipPath, stamp: TimeMsg):
    """nav_msgs/Path in base_link: one pose per sample, pose stamp = time from start, orientation = phi."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    msg = Path()
    msg.header.frame_id = BASE_FRAME
    msg.header.stamp = stamp
    sec, nsec = split_ns(tip_path.t)
    quat = pitch_quaternion(tip_path.phi).tolist()
    xz = tip_path.xz.tolist()
    poses = []
    for s, ns, (x, z), (qx, qy, qz, qw) in zip(sec, nsec, xz, quat):
        pose = PoseStamped()
        pose.header.frame_id = BASE_FRAME
        pose.header.stamp.sec, pose.header.stamp.nanosec = s, ns
        pose.pose.position.x, pose.pose.position.z = x, z
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        poses.append(pose)
    msg.poses = poses
    return msg


def joint_trajectory_message(names: Sequence[str], t: np.ndarray, stamp: TimeMsg,
                             **fields: np.ndarray):
    """trajectory_msgs/JointTrajectory: one point per sample; ``fields`` are (N, n) arrays named as the
    JointTrajectoryPoint fields (positions, velocities, accelerations, effort)."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = list(names)
    sec, nsec = split_ns(t)
    columns = {k: np.asarray(v, dtype=np.float64).tolist() for k, v in fields.items()}
    points = []
    for i, (s, ns) in enumerate(zip(sec, nsec)):
        point = JointTrajectoryPoint()
        point.time_from_start.sec, point.time_from_start.nanosec = s, ns
        for key, rows in columns.items():
            setattr(point, key, rows[i])
        points.append(point)
    msg.points = points
    return msg


def force_command_message(names: Sequence[str], t: np.ndarray, cylinder_force: np.ndarray, c0: np.ndarray,
                          cd0: np.ndarray, stamp: TimeMsg | None = None):
    """``force_command`` for the simulator's force condition: effort = cylinder force (N) at each time
    from start ``t``; the first point also carries the initial lengths ``c0`` (m) and rates ``cd0`` (m/s)."""
    msg = joint_trajectory_message(names, np.asarray(t) - t[0], stamp or TimeMsg(), effort=cylinder_force)
    msg.points[0].positions = np.asarray(c0, dtype=np.float64).tolist()
    msg.points[0].velocities = np.asarray(cd0, dtype=np.float64).tolist()
    return msg


# ------------------------------------------------------------------------------------- main()
def usage(prog: str, description: str, params: Sequence[Param]) -> str:
    """``--help`` text: what the node does and every parameter with its default."""
    lines = [f"usage: {prog} [--help] [--ros-args ...]", "", description.strip(), "", "parameters:"]
    for p in params:
        extra = f" range [{p.range[0]}, {p.range[1]}]" if p.range else ""
        extra += f" one of {', '.join(map(repr, p.choices))}" if p.choices else ""
        lines.append(f"  {p.name} (default {p.default!r}{extra}): {p.description}")
    return "\n".join(lines)


def make_executor(context=None) -> EventsExecutor:
    """The executor of every node: rclpy's EventsExecutor (timers on the steady clock, raw and typed
    subscriptions work with it here; ~20x SingleThreadedExecutor throughput)."""
    return EventsExecutor(context=context)


def spin(node: Node, executor=None) -> None:
    """``rclpy.spin`` for the EventsExecutor: its blocking ``spin()`` waits inside C++ and never lets
    Python deliver SIGINT (measured: the process ignores Ctrl-C), so it is spun one event at a time
    with a bounded wait; SIGINT then raises KeyboardInterrupt within SPIN_WAKE_S."""
    executor = executor or make_executor(node.context)
    executor.add_node(node)
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=SPIN_WAKE_S)
    finally:
        executor.remove_node(node)


def node_main(prog: str, description: str, params: Sequence[Param],
              factory: Callable[[], Node]) -> Callable[[Sequence[str] | None], int]:
    """The ``main(args=None) -> int`` entry point of a node executable (see :func:`run_node`)."""
    def main(args: Sequence[str] | None = None) -> int:
        return run_node(prog, description, params, factory, args)
    return main


def run_node(prog: str, description: str, params: Sequence[Param], factory: Callable[[], Node],
             args: Sequence[str] | None = None) -> int:
    """``main()`` of a node, shaped as ros2/demos talker.py; ``--help`` prints usage without starting ROS.

    Returns the exit code: 0 after SIGINT/shutdown, 1 when the node could not start (one logged line).
    """
    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog=prog, add_help=False)
    parser.add_argument("-h", "--help", action="store_true")
    try:
        non_ros = rclpy.utilities.remove_ros_args(argv)[1:]
    except Exception as exc:   # RCLInvalidROSArgsError: a malformed --ros-args rule
        print(f"{prog}: error: --ros-args: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    known, unknown = parser.parse_known_args(non_ros)
    if known.help:
        print(usage(prog, description, params))
        return 0
    if unknown:
        print(f"{prog}: error: argument {unknown[0]}: unrecognized (parameters go after --ros-args -p)",
              file=sys.stderr)
        return 2
    faulthandler.register(signal.SIGUSR1, all_threads=True)     # a hung node's stacks, on request (graph.stop)
    heap.keep_heap()                   # the vectorised model reuses its heap pages (model/heap.py)
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        node = factory()
        gc.freeze()      # what the node set up is long-lived: no full collection scans it (simulator._stream)
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SetupError as exc:
        rclpy.logging.get_logger(prog).error(str(exc))
        code = 1
    except Exception:
        if rclpy.ok():
            raise
        # SIGINT arrived while the node was being built: rcl calls on the shut-down context fail
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
