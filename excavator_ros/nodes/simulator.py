"""simulator: the virtual excavator; sim-time source; streams the state of each run.

Model. The URDF (parameter ``urdf_file`` or ``robot_description`` text; default generated from the config
``config_file``) is loaded into Pinocchio once (:class:`excavator_ros.model.arm.Arm`) and published latched
on ``robot_description``. Two conditions (parameter ``condition``):

``mixed`` (default, condition (c) of the paper)
    a received ``cylinder_trajectory`` (positions/velocities/accelerations of boom/stick/bucket_cylinder,
    time_from_start) is resampled to ``state_rate_hz`` (the one spline rule, trajectories.spline) and
    computed at once, vectorised, by :func:`excavator_ros.model.pipeline.mixed_from_cylinders`: joints from
    the lengths, tip by forward kinematics (eqs. 7-12), eq. (4) soil load, inverse dynamics (eqs. 1-3),
    pin forces, power and energy (eqs. 5-6).
``force`` (condition (a))
    a received ``force_command`` (JointTrajectory over the cylinder names): effort = cylinder force (N),
    positive pushing, interpolated linearly in time between points (held after the last); the FIRST point's
    positions and velocities are the initial cylinder lengths (m) and rates (m/s). The arm is integrated by
    :func:`excavator_ros.model.conditions.force` (RK4, step <= 1/``physics_rate_hz``, eq. (4) load coupled to
    the simulated tip), reported at ``state_rate_hz`` and evaluated like a mixed run (pins, power).

Streaming. Each sample publishes ``/clock`` and then one message on every state topic, all stamped with
the same sim time (header.stamp): joint_states (rad, rad/s, effort N m), cylinder_states (m, m/s, effort
N), cylinder_power (names = the cylinder names + ``total``; effort = power |F cdot| in W, eqs. 5-6;
position = energy in J since the start of the run; velocity empty), bucket_tip (PoseStamped in base_link,
orientation = bucket angle about (0, -1, 0)), digging_force (eq. 4 resistance on the bucket at the tip)
and bucket_load (resistance + weight of the material held), both WrenchStamped in base_link axes, torque
zero (applied at the tip), and pin_forces/a|b|c (wrench on boom/stick/bucket at pin A/B/C, expressed in
the frame of that body, frame_id boom/stick/bucket). Sim time starts at 0 and stays monotonic: run k+1
starts one state period after the last sample of run k. A new trajectory aborts the running run and
starts a new one.

Pacing and flow control. ``real_time_factor`` 1.0 paces samples by the wall clock (2.0: twice as fast);
0.0 streams as fast as the subscribers take it. No sample is lost in either: all publishers are reliable
+ keep_all, so DDS keeps every sample until each reliable reader has it, and the writer blocks when its
history is full (the recorder's bag count equals ``published``: test/ros). A bounded in-flight window on
top is optional: with ``inflight_window`` N > 0, every N samples the simulator waits until every matched
subscriber has acknowledged every state message (``wait_for_all_acked``, see ``_wait_acked``); it is off
(0) by default because Fast DDS acknowledges only on its periodic heartbeat (up to ~3 s per wait here). With
``wait_for_subscribers`` N > 0 a run starts streaming only once every state topic has N matched
subscribers (``run_status`` error after ``subscriber_timeout_s``).

run_status (transient_local JSON, on every change of state): ``state`` idle | running | complete | error,
``run`` (number of the last run started, from 1), ``samples`` (of that run), ``sent`` (samples of it
published so far), ``published`` (messages per state topic since the node started), ``sim_time`` (s),
``condition``, ``rejected`` (inputs rejected so far) and, after a rejection, ``error`` (one line naming
the field, or the ReachError's point and reason). A rejected input sets state ``error`` (unless a run is
being streamed: that run goes on) and changes nothing else: sim time and the last valid run are kept. A
run that starts clears ``error``.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from scipy.interpolate import interp1d
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from excavator_ros.model import conditions, cylinders, kinematics, pipeline
from excavator_ros.model.kinematics import ReachError
from excavator_ros.model.trajectories import sample_count, spline
from excavator_ros.nodes.common import (
    BASE_FRAME,
    POWER_TOTAL,
    SIMULATOR_STREAMS,
    TOPICS,
    Param,
    declare,
    final_log,
    json_status,
    load_arm,
    node_defaults,
    pitch_quaternion,
    run_node,
    split_ns,
    trajectory_arrays,
)

NODE_NAME = "simulator"
DEFAULTS = node_defaults(NODE_NAME)
CONDITION_INPUTS = {"mixed": "cylinder_trajectory", "force": "force_command"}
PIN_TOPICS = {"A": "pin_forces/a", "B": "pin_forces/b", "C": "pin_forces/c"}
#: Topics whose acknowledgements bound the in-flight window (see Simulator._wait_acked).
ACKED_STREAMS = tuple(t for t in SIMULATOR_STREAMS if t != "/clock")
PARAMS = (
    Param("config_file", DEFAULTS["config_file"], "excavator.yaml to use; empty: the installed one."),
    Param("urdf_file", DEFAULTS["urdf_file"], "URDF file of the rigid bodies; empty: generated from the config."),
    Param("robot_description", DEFAULTS["robot_description"], "URDF text instead of urdf_file."),
    Param("condition", DEFAULTS["condition"], "mixed: follow cylinder_trajectory; force: integrate "
          "force_command.", choices=tuple(CONDITION_INPUTS)),
    Param("state_rate_hz", DEFAULTS["state_rate_hz"], "Rate of the state topics (samples per sim second).",
          range=(1.0, 1.0e5)),
    Param("physics_rate_hz", DEFAULTS["physics_rate_hz"], "Internal integration rate of the force condition "
          "(largest RK4 step = 1/physics_rate_hz).", range=(1.0, 1.0e6)),
    Param("real_time_factor", DEFAULTS["real_time_factor"], "Sim seconds per wall second; 0.0: as fast as the "
          "subscribers take it.", range=(0.0, 1.0e3)),
    Param("wait_for_subscribers", DEFAULTS["wait_for_subscribers"], "Stream a run only once every state topic "
          "has this many matched subscribers.", range=(0, 1000)),
    Param("subscriber_timeout_s", DEFAULTS["subscriber_timeout_s"], "Longest wait for those subscribers (s).",
          range=(0.0, 3600.0)),
    Param("inflight_window", DEFAULTS["inflight_window"], "Samples published between waits for every "
          "subscriber's acknowledgement; 0: no waits (keep_all reliable only).", range=(0, 1000000)),
    Param("ack_timeout_s", DEFAULTS["ack_timeout_s"], "Longest wait for acknowledgements (s) before a warning.",
          range=(0.0, 3600.0)),
)


class RunStream:
    """The messages of one computed run, filled sample by sample from arrays converted once."""

    def __init__(self, arm, result: pipeline.DigResult, start_time: float) -> None:
        self.t = start_time + (result.t - result.t[0])
        self.sec, self.nsec = split_ns(self.t)
        n = result.t.size
        zeros = np.zeros(n)
        rotation = kinematics.transforms(arm, result.q)[..., :3, :3]          # (N, 3 bodies, 3, 3)
        self.rows = {
            "joint_states": (result.q.tolist(), result.qd.tolist(), result.tau.tolist()),
            "cylinder_states": (result.c.tolist(), result.cd.tolist(), result.cylinder_force.tolist()),
            "cylinder_power": (np.column_stack((result.cylinder_energy, result.energy)).tolist(), None,
                               np.column_stack((result.power, result.total_power)).tolist()),
            "bucket_tip": (np.column_stack((result.tip_xz[:, 0], zeros, result.tip_xz[:, 1])).tolist(),
                           pitch_quaternion(result.q.sum(axis=-1)).tolist()),
            "digging_force": _wrench_rows(result.digging_force_xz),
            "bucket_load": _wrench_rows(result.bucket_load_xz),
        }
        for body, (pin, topic) in enumerate(PIN_TOPICS.items()):
            wrench = result.pin_force[pin]                                      # (N, 6) base_link axes
            local = np.einsum("nji,nj->ni", rotation[:, body], wrench[:, :3]), \
                np.einsum("nji,nj->ni", rotation[:, body], wrench[:, 3:])        # R^T: into the body frame
            self.rows[topic] = (local[0].tolist(), local[1].tolist())
        self.messages = _templates(arm)
        self.size = n

    def publish(self, i: int, publishers: dict) -> None:
        """Publish sample ``i``: /clock first, then every state topic."""
        sec, nsec = self.sec[i], self.nsec[i]
        clock = self.messages["/clock"]
        clock.clock.sec, clock.clock.nanosec = sec, nsec
        publishers["/clock"].publish(clock)
        for topic, rows in self.rows.items():
            msg = self.messages[topic]
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            if isinstance(msg, JointState):
                msg.position = rows[0][i]
                if rows[1] is not None:
                    msg.velocity = rows[1][i]
                msg.effort = rows[2][i]
            elif isinstance(msg, PoseStamped):
                p, o = msg.pose.position, msg.pose.orientation
                p.x, p.y, p.z = rows[0][i]
                o.x, o.y, o.z, o.w = rows[1][i]
            else:
                f, m = msg.wrench.force, msg.wrench.torque
                f.x, f.y, f.z = rows[0][i]
                m.x, m.y, m.z = rows[1][i]
            publishers[topic].publish(msg)


def _wrench_rows(force_xz: np.ndarray) -> tuple[list, list]:
    zeros = np.zeros(force_xz.shape[0])
    return np.column_stack((force_xz[:, 0], zeros, force_xz[:, 1])).tolist(), np.zeros((zeros.size, 3)).tolist()


def _templates(arm) -> dict:
    """One reusable message per stream topic, with names and frames set."""
    out = {"/clock": Clock()}
    for topic, names in (("joint_states", arm.joint_names), ("cylinder_states", arm.cylinder_names),
                         ("cylinder_power", (*arm.cylinder_names, POWER_TOTAL))):
        out[topic] = JointState(name=list(names))
    out["bucket_tip"] = PoseStamped()
    out["bucket_tip"].header.frame_id = BASE_FRAME
    for topic in ("digging_force", "bucket_load"):
        out[topic] = WrenchStamped()
        out[topic].header.frame_id = BASE_FRAME
    for body, topic in zip(arm.link_names, PIN_TOPICS.values()):
        out[topic] = WrenchStamped()
        out[topic].header.frame_id = body
    return out


class Simulator(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.p = declare(self, PARAMS)
        self.arm = load_arm(self.p["config_file"], self.p["urdf_file"], self.p["robot_description"])
        self.condition = self.p["condition"]
        self.input_topic = CONDITION_INPUTS[self.condition]
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._stop = threading.Event()
        self._next_time = 0.0
        self._status = {"state": "idle", "run": 0, "samples": 0, "sent": 0, "sim_time": 0.0,
                        "condition": self.condition, "rejected": 0,
                        "published": dict.fromkeys(SIMULATOR_STREAMS, 0)}
        self._status_pub = self.create_publisher(String, "run_status", TOPICS["run_status"].qos)
        description = self.create_publisher(String, "robot_description", TOPICS["robot_description"].qos)
        description.publish(String(data=self.arm.urdf_text))
        self.streams = {t: self.create_publisher(TOPICS[t].msg_class, t, TOPICS[t].qos) for t in SIMULATOR_STREAMS}
        spec = TOPICS[self.input_topic]
        self.create_subscription(spec.msg_class, self.input_topic, self._on_input, spec.qos)
        self._publish_status()
        self.get_logger().info(f"{self.condition} condition: waiting for {self.input_topic}; "
                               f"state {self.p['state_rate_hz']} Hz, real_time_factor {self.p['real_time_factor']}")

    # ----------------------------------------------------------------------------------- input
    def _on_input(self, msg) -> None:
        """Validate and compute a received trajectory (in this callback: a rejection never touches the run
        being streamed), then stream it as the next run."""
        names = self.arm.cylinder_names
        try:
            if self.condition == "mixed":
                data = trajectory_arrays(self.input_topic, msg, names, ("positions", "velocities", "accelerations"))
            else:
                data = trajectory_arrays(self.input_topic, msg, names, ("effort",), ("positions", "velocities"))
        except ValueError as exc:
            self._reject(str(exc))
            return
        compute = self._mixed_run if self.condition == "mixed" else self._force_run
        try:
            result = compute(data)
        except ReachError as exc:
            self._reject(f"{self.input_topic}: point {exc.index}: {exc.reason}: {exc}")
            return
        except ValueError as exc:
            self._reject(f"{self.input_topic}: {exc}")
            return
        self._start(result)

    def _state_times(self, t: np.ndarray) -> np.ndarray:
        return np.linspace(t[0], t[-1], sample_count(t[-1] - t[0], self.p["state_rate_hz"]))

    def _mixed_run(self, data: dict) -> pipeline.DigResult:
        """Condition (c) on the trajectory resampled at the state rate (module docstring)."""
        t = self._state_times(data["t"])
        values = spline(data["t"], np.hstack((data["positions"], data["velocities"], data["accelerations"])))(t)
        c, cd, cdd = np.split(values, 3, axis=1)
        return pipeline.mixed_from_cylinders(self.arm, t, c, cd, cdd, condition="mixed")

    def _force_run(self, data: dict) -> pipeline.DigResult:
        """Condition (a): integrate under the commanded forces from the first point's lengths and rates."""
        t = self._state_times(data["t"])
        q0, qd0 = cylinders.joints_from_lengths(self.arm, data["positions"], data["velocities"])[:2]
        force_at = interp1d(data["t"], data["effort"], axis=0, bounds_error=False,
                            fill_value=(data["effort"][0], data["effort"][-1]), assume_sorted=True)
        forced = conditions.force(self.arm, t, force_at, q0, qd0, conditions.SoilCoupledLoad(self.arm),
                                  dt=1.0 / self.p["physics_rate_hz"])
        return pipeline.mixed_from_cylinders(self.arm, forced.t, forced.c, forced.cd, forced.cdd,
                                             condition="force")

    # ------------------------------------------------------------------------------- run control
    def _start(self, result: pipeline.DigResult) -> None:
        """Abort the running run (if any) and stream ``result`` as the next run, in the worker thread."""
        self._halt()
        stream = RunStream(self.arm, result, self._next_time)
        self._update(state="running", run=self._status["run"] + 1, samples=stream.size, sent=0, error=None)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run, args=(stream, self._stop), daemon=True)
        self._worker.start()

    def _halt(self) -> None:
        if self._worker is not None:
            self._stop.set()
            self._worker.join()
            self._worker = None

    def _run(self, stream: RunStream, stop: threading.Event) -> None:
        if not self._wait_for_subscribers(stop):
            return
        self.get_logger().info(f"run {self._status['run']}: {stream.size} samples, sim time "
                               f"{stream.t[0]:.3f}..{stream.t[-1]:.3f} s")
        self._stream(stream, stop)

    def _wait_for_subscribers(self, stop: threading.Event) -> bool:
        wanted = self.p["wait_for_subscribers"]
        deadline = time.monotonic() + self.p["subscriber_timeout_s"]
        while min(pub.get_subscription_count() for pub in self.streams.values()) < wanted:
            if stop.wait(0.02):
                return False
            if time.monotonic() > deadline:
                short = [t for t, pub in self.streams.items() if pub.get_subscription_count() < wanted]
                self._update(state="error", error=f"wait_for_subscribers: fewer than {wanted} subscribers on "
                             f"{', '.join(short)} after {self.p['subscriber_timeout_s']} s")
                self.get_logger().error(self._status["error"])
                return False
        return True

    def _stream(self, stream: RunStream, stop: threading.Event) -> None:
        rtf, window = self.p["real_time_factor"], self.p["inflight_window"]
        wall_start, published = time.monotonic(), self._status["published"]
        for i in range(stream.size):
            if rtf > 0.0:
                due = wall_start + (stream.t[i] - stream.t[0]) / rtf
                if stop.wait(max(due - time.monotonic(), 0.0)):
                    break
            elif stop.is_set():
                break
            if not self.context.ok():
                return
            stream.publish(i, self.streams)
            with self._lock:
                for topic in published:
                    published[topic] += 1
                self._status["sent"] = i + 1
                self._status["sim_time"] = stream.t[i]
            self._next_time = stream.t[i] + 1.0 / self.p["state_rate_hz"]
            if window and (i + 1) % window == 0:
                self._wait_acked(stop)
        else:
            self._update(state="complete")
            self.get_logger().info(f"run {self._status['run']} complete: {stream.size} samples streamed in "
                                   f"{time.monotonic() - wall_start:.2f} s wall")

    def _wait_acked(self, stop: threading.Event) -> None:
        """Block until every matched subscriber acknowledged everything published on the state topics.

        /clock is left out: every use_sim_time node reads it best effort (rclpy's TimeSource). Fast DDS
        acknowledges on its periodic heartbeat, so each wait takes up to that period (~3 s measured here):
        hence ``inflight_window`` 0 (off) by default.
        """
        timeout = Duration(seconds=self.p["ack_timeout_s"])
        for topic in ACKED_STREAMS:
            if stop.is_set():
                return
            pub = self.streams[topic]
            if pub.get_subscription_count() and not pub.wait_for_all_acked(timeout):
                self.get_logger().warning(f"{topic}: subscribers did not acknowledge within "
                                          f"{self.p['ack_timeout_s']} s")

    # ----------------------------------------------------------------------------------- status
    def _reject(self, error: str) -> None:
        """Log and report a rejected input; a run being streamed goes on (its state stays running)."""
        self.get_logger().error(f"rejected: {error}")
        streaming = self._worker is not None and self._worker.is_alive() and self._status["state"] == "running"
        self._update(error=error, rejected=self._status["rejected"] + 1, **({} if streaming else {"state": "error"}))

    def _update(self, **fields) -> None:
        with self._lock:
            self._status.update(fields)
        self._publish_status()

    def _publish_status(self) -> None:
        if not self.context.ok():
            return
        with self._lock:
            status = {k: v for k, v in self._status.items() if v is not None}
            status["published"] = dict(status["published"])
        self._status_pub.publish(String(data=json_status(**status)))

    def destroy_node(self) -> None:
        self._halt()
        final_log(self, f"stopped; published {self._status['published']}")
        super().destroy_node()


def main(args=None) -> int:
    return run_node(NODE_NAME, __doc__, PARAMS, Simulator, args)


if __name__ == "__main__":
    raise SystemExit(main())
