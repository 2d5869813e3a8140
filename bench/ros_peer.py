"""The middleware ceiling: bare rclpy publisher -> subscriber across two processes.

The peer of the ROS pipeline benchmark (issue 6). One process publishes, per state sample, the same
messages as the simulator (``excavator_ros.nodes.common.SIMULATOR_STREAMS`` with the types and QoS of
its topic table: ``/clock`` on the samples the simulator's default ``clock_rate_hz`` picks
(``clock_samples``), three ``sensor_msgs/JointState``, one ``geometry_msgs/PoseStamped``, five
``geometry_msgs/WrenchStamped``), reliable and keep_all, as fast as the middleware takes them; another
process receives them raw (serialized, as the bag recorder does) with ``rclpy.experimental.EventsExecutor``
and counts them. No model, no bag writing, no flow control beyond what reliable keep_all gives: what
this pair reaches is the most any node graph on this machine can move.

The messages are serialized before the clock starts (rclpy ``serialize_message``) and published as bytes
(``Publisher.publish(bytes)``), as the simulator publishes its pre-serialized rows: the ceiling of the
middleware itself. ``--objects`` publishes message objects instead, refilled per sample (what a plain
rclpy node does; the serialization then happens inside ``publish``).

With ``--paced`` the publisher sends sample ``i`` at ``start + i / rate`` by the wall clock (absolute
deadlines, paced as the simulator paces: ``excavator_ros.nodes.common.wait_until`` with the simulator's
default ``spin_wait_s``): the peer of the real-time jitter figure. The subscriber always records the
``time.monotonic()`` receipt time of every ``joint_states`` message, as bench/probe.py does for the
simulator, so both jitter figures come from the same computation.

Run by bench/ros_bench.py (each process on the harness's own ROS_DOMAIN_ID, localhost discovery)::

    python -m bench.ros_peer subscribe --samples N --rate-hz R --out sub.json [--leave FILE]
    python -m bench.ros_peer publish --samples N --rate-hz R [--paced] [--objects] --out pub.json

Both write a JSON of wall-clock times (``time.time()``, one clock for both processes) and counts.
"""
from __future__ import annotations

import argparse
import array
import json
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from excavator_ros.model.config import CYLINDER_NAMES, JOINT_NAMES
from excavator_ros.nodes.common import (
    POWER_TOTAL,
    SIMULATOR_STREAMS,
    STREAM_QOS,
    TOPICS,
    clock_samples,
    node_defaults,
    time_msg,
    wait_until,
)

#: The simulator's pacing and /clock rate (config/nodes.yaml), so the peer paces and clocks the same way.
SPIN_WAIT_S = node_defaults("simulator")["spin_wait_s"]
CLOCK_RATE_HZ = node_defaults("simulator")["clock_rate_hz"]

# JointState channel names per topic; every other stream carries no names.
JOINT_STATE_NAMES: dict[str, tuple[str, ...]] = {
    "joint_states": JOINT_NAMES,
    "cylinder_states": CYLINDER_NAMES,
    "cylinder_power": CYLINDER_NAMES + (POWER_TOTAL,),
}
# topic -> (type, JointState names or None): one message of each per state sample, as the simulator.
STREAMED_TOPICS: dict[str, tuple[type, tuple[str, ...] | None]] = {
    topic: (TOPICS[topic].msg_class, JOINT_STATE_NAMES.get(topic)) for topic in SIMULATOR_STREAMS}


def message_template(msg_type: type, names: tuple[str, ...] | None) -> object:
    """One message of ``msg_type``, built once per topic and refilled for every sample (the fastest way
    rclpy publishes: no per-sample object construction)."""
    if msg_type is Clock:
        return Clock()
    if msg_type is JointState:
        msg = JointState(name=list(names))
    elif msg_type is PoseStamped:
        msg = PoseStamped()
        msg.pose.orientation.w = 1.0
    else:
        msg = WrenchStamped()
    msg.header.frame_id = "base_link"
    return msg


def fill(msg: object, sample: int, rate_hz: float) -> None:
    """Refill ``msg`` for one sample as the simulator fills it: the sim-time stamp and the numbers."""
    value = float(sample)
    if isinstance(msg, Clock):
        msg.clock = time_msg(sample / rate_hz)
        return
    msg.header.stamp = time_msg(sample / rate_hz)
    if isinstance(msg, JointState):
        values = array.array("d", [value] * len(msg.name))
        msg.position = values
        msg.velocity = values
        msg.effort = values
    elif isinstance(msg, PoseStamped):
        msg.pose.position.x = value
    else:
        msg.wrench.force.x = value
        msg.wrench.torque.y = value


def clock_mask(samples: int, rate_hz: float) -> list[bool]:
    """The samples that carry /clock, as the simulator picks them at its default clock_rate_hz."""
    return clock_samples(np.arange(samples) / rate_hz, CLOCK_RATE_HZ).tolist()


def expected_messages(samples: int, rate_hz: float) -> int:
    """Messages of ``samples`` state samples: one per state topic each, plus the /clock samples."""
    return samples * (len(STREAMED_TOPICS) - 1) + sum(clock_mask(samples, rate_hz))


class PeerPublisher(Node):
    """Publishes ``samples`` samples of every streamed topic once every topic has a subscriber."""

    def __init__(self) -> None:
        super().__init__("bench_peer_publisher")
        self.pubs = {topic: (self.create_publisher(msg_type, topic, STREAM_QOS), message_template(msg_type, names))
                     for topic, (msg_type, names) in STREAMED_TOPICS.items()}

    def wait_for_subscribers(self, deadline_s: float) -> None:
        end = time.monotonic() + deadline_s
        while any(pub.get_subscription_count() < 1 for pub, _ in self.pubs.values()):
            if time.monotonic() > end:
                raise TimeoutError(f"no subscriber matched within {deadline_s} s")
            time.sleep(0.01)

    def serialized(self, samples: int, rate_hz: float) -> dict[str, list[bytes]]:
        """Every message of the run, serialized (outside the timing)."""
        out = {}
        for topic, (_, msg) in self.pubs.items():
            rows = []
            for sample in range(samples):
                fill(msg, sample, rate_hz)
                rows.append(serialize_message(msg))
            out[topic] = rows
        return out

    def publish_all(self, samples: int, rate_hz: float, paced: bool, objects: bool, ack_timeout_s: float) -> dict:
        with_clock = clock_mask(samples, rate_hz)
        rows = None if objects else self.serialized(samples, rate_hz)
        topics = [(topic, pub, msg, None if rows is None else rows[topic]) for topic, (pub, msg) in self.pubs.items()]
        state_topics, clock = topics[1:], topics[0]
        start = time.time()
        start_perf = time.perf_counter()
        never = threading.Event()
        published = 0
        for sample in range(samples):
            if paced:
                wait_until(start_perf + sample / rate_hz, never, SPIN_WAIT_S)
            for _, pub, msg, data in ([clock] if with_clock[sample] else []) + state_topics:
                if data is None:
                    fill(msg, sample, rate_hz)
                    pub.publish(msg)
                else:
                    pub.publish(data[sample])
                published += 1
        published_wall_s = time.time()
        acked = all(pub.wait_for_all_acked(rclpy.duration.Duration(seconds=ack_timeout_s))
                    for pub, _ in self.pubs.values())
        return {"start_wall_s": start, "published_wall_s": published_wall_s, "acked_wall_s": time.time(),
                "all_acked": acked, "published": published}


class PeerSubscriber(Node):
    """Counts raw messages on every streamed topic; done when ``expected`` have arrived."""

    def __init__(self, expected: int, executor: object) -> None:
        super().__init__("bench_peer_subscriber")
        self.expected = expected
        self.received = {topic: 0 for topic in STREAMED_TOPICS}
        self.first_wall_s: float | None = None
        self.last_wall_s: float | None = None
        self.state_monotonic_s: list[float] = []
        self.done = executor.create_future()
        for topic, (msg_type, _) in STREAMED_TOPICS.items():
            self.create_subscription(msg_type, topic, self._counter(topic), STREAM_QOS, raw=True)

    def _counter(self, topic: str):
        def on_message(_serialized: bytes) -> None:
            now = time.time()
            if self.first_wall_s is None:
                self.first_wall_s = now
            self.last_wall_s = now
            if topic == "joint_states":
                self.state_monotonic_s.append(time.monotonic())
            self.received[topic] += 1
            if sum(self.received.values()) >= self.expected and not self.done.done():
                self.done.set_result(True)
        return on_message


def run_publisher(args: argparse.Namespace) -> dict:
    node = PeerPublisher()
    try:
        node.wait_for_subscribers(args.deadline_s)
        return node.publish_all(args.samples, args.rate_hz, args.paced, args.objects, args.deadline_s)
    finally:
        node.destroy_node()


def run_subscriber(args: argparse.Namespace) -> dict:
    executor = EventsExecutor()
    node = PeerSubscriber(expected_messages(args.samples, args.rate_hz), executor)
    executor.add_node(node)
    try:
        executor.spin_until_future_complete(node.done, timeout_sec=args.deadline_s)
        result = {"received": node.received, "first_wall_s": node.first_wall_s,
                  "last_wall_s": node.last_wall_s, "state_monotonic_s": node.state_monotonic_s,
                  "complete": node.done.done()}
        args.out.write_text(json.dumps(result))
        # Leave only once the publisher's process has ended (the harness then creates ``--leave``): Fast
        # DDS 3.2 can deadlock when a participant is destroyed while it handles the removal of a remote
        # one (excavator_ros.cli.graph.ProcessGraph.stop). The publisher's topics vanishing is not enough:
        # they go before its participant is destroyed.
        end = time.monotonic() + args.deadline_s
        while args.leave is not None and not args.leave.exists() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        return result
    finally:
        executor.shutdown()
        node.destroy_node()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("publish", "subscribe"))
    parser.add_argument("--samples", type=int, required=True, help="state samples (messages per topic)")
    parser.add_argument("--rate-hz", type=float, default=1000.0, help="state rate for the sim-time stamps")
    parser.add_argument("--paced", action="store_true", help="publish at --rate-hz by the wall clock")
    parser.add_argument("--objects", action="store_true", help="publish message objects, not pre-serialized bytes")
    parser.add_argument("--deadline-s", type=float, default=120.0, help="give up waiting after this")
    parser.add_argument("--out", type=Path, required=True, help="JSON written at the end")
    parser.add_argument("--leave", type=Path, help="subscriber: leave the graph only once this file exists")
    args = parser.parse_args(argv)
    rclpy.init()
    result: dict = {}
    try:
        result = run_publisher(args) if args.role == "publish" else run_subscriber(args)
    except (KeyboardInterrupt, ExternalShutdownException):
        result = {"interrupted": True}
    finally:
        rclpy.try_shutdown()
        args.out.write_text(json.dumps(result))


if __name__ == "__main__":
    main()
