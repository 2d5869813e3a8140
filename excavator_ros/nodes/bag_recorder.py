"""bag_recorder: records topics of the excavator graph into a rosbag2 bag (rosbags, format version 9).

Subscriptions are raw (``create_subscription(..., raw=True)``): CDR bytes go to the bag untouched, nothing
is deserialised in the hot path. QoS: reliable + keep_all for streams (no sample lost, the publisher is
back-pressured), reliable + transient_local for the latched topics (robot_description, bucket_tip_path,
cylinder_trajectory, force_command, run_status). Topics of the contract table have known types; any other
name in ``topics`` is subscribed as soon as it appears in the graph with its advertised type.

Bag time stamps are sim time and deterministic: for a message whose CDR starts with a time stamp (every
``std_msgs/Header`` message and ``rosgraph_msgs/Clock``) the stamp is read from the bytes; other messages
(std_msgs/String) get, with ``stamp_clock`` ``node`` (default), the node's clock (``use_sim_time`` = the
simulator's /clock, through rclpy's TimeSource), or with ``recorded_clock`` the time of the latest
``/clock`` message this recorder wrote (0 before the first): the same sim time without a second /clock
subscription and its callback per clock tick (the launcher uses it). Topic names in the bag
are the resolved names (``/joint_states``, or ``/ex1/joint_states`` in namespace ``/ex1``).

Throughput: the executor dispatches one callback per message event, and Fast DDS finds each new sample
by a linear search of the reader's history (``History::get_change``), so a recorder that trails the
simulator slows down as its readers' queues grow. Each callback therefore also takes, through the
subscription's handle, up to ``DRAIN_MAX`` more messages already waiting on its topic (the events of
those then find nothing and cost no Python call). Measured on the 1 kHz dig (docs/benchmarks.md): CPU
per recorded message down from about 18 to 13 us, RTF up by about 15 %. Per topic, messages keep their
order.

Crash survival: the open MCAP chunk is written out every ``flush_period_s`` (sqlite3: committed), so a
SIGKILL loses at most that much; ``excavator bag-repair DIR`` (:func:`excavator_ros.io.bags.repair`) then
rebuilds the summary and metadata.yaml. An existing bag path is refused (error logged, exit code 1).

Readiness: once every subscription exists the node publishes ``recorder_status`` (transient_local JSON:
``{"state": "recording", "bag": ..., "topics": [...], "counts": {topic: messages written},
"matched": {topic: matched publishers}}``), then again whenever counts or matches changed, checked every
``status_period_s``. The launcher (excavator_ros.cli.graph) starts the simulator once this is received,
and the nodes that trigger a run only once ``matched`` shows the simulator's streams; the simulator also
waits for matched subscribers itself (``wait_for_subscribers``) before it streams.
"""
from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from excavator_ros.io.bags import STORAGES, BagError, BagWriter, cdr_leading_time_ns, leads_with_time
from excavator_ros.nodes.common import (
    RECORDED_BY_DEFAULT,
    TOPICS,
    Param,
    SetupError,
    TopicSpec,
    declare,
    final_log,
    json_status,
    node_defaults,
    node_main,
)

NODE_NAME = "bag_recorder"
#: Most messages one subscription callback takes beyond its own (see :meth:`BagRecorder._record`).
DRAIN_MAX = 256
DEFAULTS = node_defaults(NODE_NAME)
PARAMS = (
    Param("bag_path", DEFAULTS["bag_path"], "Bag folder to create (must not exist). Empty: "
          "rosbag2_<date>-<time> in the working directory."),
    Param("storage", DEFAULTS["storage"], "Storage plugin.", choices=tuple(STORAGES)),
    Param("topics", list(RECORDED_BY_DEFAULT), "Topics to record (relative names follow the namespace)."),
    Param("flush_period_s", DEFAULTS["flush_period_s"], "Write the open chunk to disk at least this often "
          "(s): the most a SIGKILL loses.", range=(0.01, 60.0)),
    Param("status_period_s", DEFAULTS["status_period_s"], "Period of recorder_status updates and graph "
          "polling for topics of unknown type (s).", range=(0.001, 60.0)),
    Param("stamp_clock", DEFAULTS["stamp_clock"], "Bag time of messages without a leading stamp: node (the "
          "node's clock) or recorded_clock (the latest /clock recorded).", choices=("node", "recorded_clock")),
    Param("metadata_json", DEFAULTS["metadata_json"], "JSON object stored in the bag's custom_data (one "
          "entry per key; non-string values JSON-encoded), e.g. the run's profile, duration and condition."),
)


def custom_data_from_json(text: str) -> dict[str, str]:
    """custom_data entries of the ``metadata_json`` parameter; SetupError if it is not a JSON object."""
    if not text:
        return {}
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SetupError(f"parameter metadata_json = {text!r}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise SetupError(f"parameter metadata_json = {text!r}: must be a JSON object")
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}


class BagRecorder(Node):
    """Raw, crash-tolerant recorder of the configured topics."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare(self, PARAMS)
        bag_path = Path(p["bag_path"] or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
        try:
            self.writer = BagWriter(bag_path, p["storage"], custom_data_from_json(p["metadata_json"]))
        except BagError as exc:
            raise SetupError(f"parameter bag_path: {exc}") from None
        self.bag_path = bag_path
        self._known = {self.resolve_topic_name(name): spec for name, spec in TOPICS.items()}
        self._recorded_clock = p["stamp_clock"] == "recorded_clock"
        self._clock_topic = self.resolve_topic_name("/clock")
        self._latest_clock_ns = 0
        self._pending = []      # resolved names of topics whose type is not known yet
        self._recorders = {}    # resolved name -> raw subscription
        for name in dict.fromkeys(p["topics"]):
            resolved = self.resolve_topic_name(name)
            if resolved in self._known:
                self._record(resolved, self._known[resolved])
            else:
                self._pending.append(resolved)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._status_pub = self.create_publisher(String, "recorder_status", TOPICS["recorder_status"].qos)
        self._last_status = None
        self.create_timer(p["flush_period_s"], self.writer.flush, clock=steady)
        self.create_timer(p["status_period_s"], self._tick, clock=steady)
        self._publish_status()
        self.get_logger().info(f"recording {len(self.writer.counts)} topics into {bag_path}"
                               + (f", waiting for the type of {self._pending}" if self._pending else ""))

    def _record(self, resolved: str, spec: TopicSpec) -> None:
        self.writer.add_topic(resolved, spec.msgtype, [spec.bag_qos])
        write = self.writer.write
        clock = self.get_clock()

        if resolved == self._clock_topic:
            def stamp_of(data: bytes) -> int:
                self._latest_clock_ns = stamp = cdr_leading_time_ns(data)
                return stamp
        elif leads_with_time(spec.msgtype):
            stamp_of = cdr_leading_time_ns
        elif self._recorded_clock:
            def stamp_of(_data: bytes) -> int:
                return self._latest_clock_ns
        else:
            def stamp_of(_data: bytes) -> int:
                return clock.now().nanoseconds

        subscription = None
        msg_class = spec.msg_class

        def on_message(data: bytes) -> None:
            write(resolved, stamp_of(data), data)
            # Drain what else this reader holds now (at most DRAIN_MAX): one executor dispatch then
            # takes a batch, and the reader's history stays short (module doc, "Throughput").
            take = subscription.handle.take_message
            for _ in range(DRAIN_MAX):
                taken = take(msg_class, True)
                if taken is None:
                    return
                write(resolved, stamp_of(taken[0]), taken[0])

        subscription = self.create_subscription(msg_class, resolved, on_message, spec.qos, raw=True)
        self._recorders[resolved] = subscription

    def _tick(self) -> None:
        if self._pending:
            advertised = dict(self.get_topic_names_and_types())
            for resolved in [t for t in self._pending if t in advertised]:
                self._pending.remove(resolved)
                self._record(resolved, TopicSpec(resolved, advertised[resolved][0], latched=False))
                self.get_logger().info(f"recording {resolved} ({advertised[resolved][0]})")
        self._publish_status()

    def _publish_status(self) -> None:
        counts = dict(self.writer.counts)
        matched = {topic: sub.get_publisher_count() for topic, sub in self._recorders.items()}
        if (counts, matched) == self._last_status:
            return
        self._last_status = (counts, matched)
        self._status_pub.publish(String(data=json_status(state="recording", bag=str(self.bag_path),
                                                         topics=sorted(counts), pending=self._pending,
                                                         counts=counts, matched=matched)))

    def destroy_node(self) -> None:
        """Close the bag (summary + metadata.yaml) before the node goes."""
        self.writer.close()
        final_log(self, f"closed {self.bag_path}: {sum(self.writer.counts.values())} messages")
        super().destroy_node()


main = node_main(NODE_NAME, __doc__, PARAMS, BagRecorder)


if __name__ == "__main__":
    raise SystemExit(main())
