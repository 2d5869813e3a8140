"""Benchmark probe: a subscriber process that timestamps what the simulator streams, by the wall clock.

Started by bench/ros_bench.py on the graph's ROS domain before the graph itself (it writes ``--ready``
once its subscriptions exist). It records

* the receipt time of every ``joint_states`` message (raw subscription: no deserialisation, so the
  probe adds as little as possible to the timing it measures), both ``time.time()`` (one clock shared
  with the harness, for the start -> first state latency) and ``time.monotonic()`` (for the periods);
* every ``run_status`` and ``recorder_status`` (latched JSON, transient_local subscriptions) with its
  receipt time;

and ends once ``run_status`` reported ``complete`` (and a ``recorder_status`` shows every message of it in
the bag: ``excavator_ros.cli.graph.recorded_all``) or ``error``, or at ``--deadline-s``, writing everything
to ``--out`` as JSON. ``bag_complete_wall_s`` is the receipt time of that first covering recorder_status:
the end of a run as the bag sees it (the recorder publishes its status every ``status_period_s``, which
the bench sets to a few ms). Jitter is computed from the monotonic receipt times by the harness.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from excavator_ros.cli.graph import recorded_all
from excavator_ros.nodes.common import TOPICS

FINAL_STATES = ("complete", "error")
#: How often the probe checks whether its joint_states subscription has matched the simulator (s).
MATCH_POLL_S = 0.01


class Probe(Node):
    """Receipt times of joint_states and the run_status sequence."""

    def __init__(self, executor: object, matched: Path | None = None, every_state: bool = True) -> None:
        super().__init__("bench_probe")
        self.state_wall_s: list[float] = []
        self.state_monotonic_s: list[float] = []
        self.statuses: list[dict] = []
        self.final: dict | None = None                 # the complete / error run_status
        self.recorder: dict | None = None              # the latest recorder_status
        self.bag_complete_wall_s: float | None = None
        self.done = executor.create_future()
        self._states = self.create_subscription(JointState, "joint_states", self._on_state,
                                                TOPICS["joint_states"].qos, raw=True)
        self.create_subscription(String, "run_status", self._on_status, TOPICS["run_status"].qos)
        self.create_subscription(String, "recorder_status", self._on_recorder, TOPICS["recorder_status"].qos)
        self._every_state = every_state
        self._matched = matched
        self._match_timer = self.create_timer(MATCH_POLL_S, self._check_matched) if matched else None

    def _check_matched(self) -> None:
        """Touch ``matched`` once joint_states has a matched publisher (the simulator's writer), so the
        bench triggers the run only when no state can reach the graph before this reader."""
        if self._states.get_publisher_count() >= 1:
            self._matched.touch()
            self._match_timer.cancel()

    def _on_state(self, _serialized: bytes) -> None:
        self.state_monotonic_s.append(time.monotonic())
        if not self.state_wall_s:
            self.state_wall_s.append(time.time())
            if not self._every_state:
                # Throughput runs need only the first receipt: leaving the graph then means the probe
                # neither competes with the graph for the two cores nor is a second joint_states reader
                # the simulator has to send to (a user's run has neither).
                self.destroy_subscription(self._states)

    def _on_status(self, msg: String) -> None:
        status = {"wall_s": time.time(), "monotonic_s": time.monotonic()}
        try:
            status["status"] = json.loads(msg.data)
        except json.JSONDecodeError:
            status["status"] = {"state": "unparsable", "data": msg.data}
        self.statuses.append(status)
        if status["status"].get("state") in FINAL_STATES and self.final is None:
            self.final = status["status"]
        self._check_done(status["wall_s"])

    def _on_recorder(self, msg: String) -> None:
        now = time.time()
        try:
            self.recorder = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        self._check_done(now)

    def _check_done(self, now: float) -> None:
        if self.final is None or self.done.done():
            return
        if self.final.get("state") == "complete" and self.bag_complete_wall_s is None:
            if not recorded_all(self.recorder, self.final, "/"):
                return
            self.bag_complete_wall_s = now
        self.done.set_result(True)

    def result(self) -> dict:
        return {"first_state_wall_s": self.state_wall_s[0] if self.state_wall_s else None,
                "state_monotonic_s": self.state_monotonic_s, "statuses": self.statuses,
                "bag_complete_wall_s": self.bag_complete_wall_s, "finished": self.done.done()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON written at the end")
    parser.add_argument("--ready", type=Path, required=True, help="file created once subscribed")
    parser.add_argument("--matched", type=Path, help="file created once joint_states has a matched publisher")
    parser.add_argument("--deadline-s", type=float, default=600.0, help="give up waiting after this")
    parser.add_argument("--first-state-only", action="store_true",
                        help="unsubscribe joint_states after the first message (throughput runs)")
    args, ros_args = parser.parse_known_args(argv)
    rclpy.init(args=ros_args)
    executor = EventsExecutor()
    node = Probe(executor, args.matched, every_state=not args.first_state_only)
    executor.add_node(node)
    args.ready.touch()
    try:
        executor.spin_until_future_complete(node.done, timeout_sec=args.deadline_s)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        args.out.write_text(json.dumps(node.result()))
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
