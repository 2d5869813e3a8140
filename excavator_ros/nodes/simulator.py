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
    positive pushing, interpolated linearly in time between points, held after the last
    (:func:`excavator_ros.model.conditions.piecewise_linear`); the FIRST point's positions and velocities
    are the initial cylinder lengths (m) and rates (m/s). The arm is integrated by
    :func:`excavator_ros.model.conditions.force` (RK4, step <= 1/``physics_rate_hz``, eq. (4) load coupled to
    the simulated tip), reported at ``state_rate_hz`` and evaluated like a mixed run (pins, power).

Streaming. Each sample publishes one message on every state topic, all stamped with the same sim time
(header.stamp), preceded by ``/clock`` on the first sample of each clock period (``clock_rate_hz`` of sim
time, 0.0: every sample) and on the run's last sample (:func:`excavator_ros.io.topics.clock_samples`): joint_states (rad, rad/s, effort N m), cylinder_states (m, m/s, effort
N), cylinder_power (names = the cylinder names + ``total``; effort = power |F cdot| in W, eqs. 5-6;
position = energy in J since the start of the run; velocity empty), bucket_tip (PoseStamped in base_link,
orientation = bucket angle about (0, -1, 0)), digging_force (eq. 4 resistance on the bucket at the tip)
and bucket_load (resistance + weight of the material held), both WrenchStamped in base_link axes, torque
zero (applied at the tip), and pin_forces/a|b|c (wrench on boom/stick/bucket at pin A/B/C, expressed in
the frame of that body, frame_id boom/stick/bucket). Sim time starts at 0 and stays monotonic: run k+1
starts one state period after the last sample of run k. A new trajectory aborts the running run and
starts a new one.

Pacing and flow control. ``real_time_factor`` 1.0 paces samples by the wall clock (2.0: twice as fast):
the streaming thread sleeps until ``spin_wait_s`` before each sample's deadline and busy-waits the rest
(:func:`excavator_ros.nodes.common.wait_until`), so a late wake-up of the sleep does not delay the sample.
0.0 streams as fast as the subscribers take it. The messages of a run are serialized vectorised and
published as CDR bytes (:class:`RunStream`). No sample is lost in either mode: all publishers are reliable + keep_all,
so DDS keeps every sample until each reliable reader has it, and the writer blocks when its history is
full (the recorder's bag count equals ``published``: test/ros); a publish that fails (rclpy RCLError, e.g.
a full history blocked for longer than the writer's max_blocking_time) ends the run with run_status
error. A bounded in-flight window on top is
optional: with ``inflight_window`` N > 0, every N samples the simulator waits until every matched
subscriber has acknowledged every state message (``wait_for_all_acked``, see ``_wait_acked``); it is off
(0) by default (each wait lasts up to one writer heartbeat period: 3 s with Fast DDS defaults, ~10 ms with
config/fastdds_profiles.xml, which the launcher sets). With ``wait_for_subscribers`` N > 0 a run starts
streaming only once every state topic has N reliable subscribers and the writer has matched every
subscriber discovered (best-effort readers, such as the /clock readers of use_sim_time nodes, do not
count: they must not stand in for a recorder not matched yet); ``run_status`` error after
``subscriber_timeout_s``.

run_status (transient_local JSON, on every change of state): ``state`` idle | running | complete | error,
``run`` (number of the last run started, from 1), ``samples`` (of that run), ``sent`` (samples of it
published so far), ``published`` (messages per state topic since the node started), ``sim_time`` (s),
``condition``, ``rejected`` (inputs rejected so far), after a real-time run (``real_time_factor`` > 0)
``lateness_ms`` {p50, p99, max}: how late the publishing of each sample began after its wall-clock
deadline, i.e. the simulator's own share of the period jitter a subscriber sees, and, after a
rejection, ``error`` (one line naming the field, or the ReachError's point and reason). A rejected
input sets state ``error`` (unless a run is being streamed: that run goes on) and changes nothing
else: sim time and the last valid run are kept. A run that starts clears ``error``.
"""
from __future__ import annotations

import gc
import threading
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from std_msgs.msg import String

from excavator_ros.io import cdr
from excavator_ros.model import conditions, cylinders, kinematics, pipeline
from excavator_ros.model.kinematics import ReachError
from excavator_ros.model.trajectories import sample_count, spline
from excavator_ros.nodes.common import (
    BASE_FRAME,
    PIN_TOPICS,
    POWER_TOTAL,
    SIMULATOR_STREAMS,
    TOPICS,
    Param,
    clock_samples,
    declare,
    final_log,
    json_status,
    load_arm,
    model_params,
    node_defaults,
    node_main,
    pitch_quaternion,
    trajectory_arrays,
    wait_until,
)

NODE_NAME = "simulator"
DEFAULTS = node_defaults(NODE_NAME)
CONDITION_INPUTS = {"mixed": "cylinder_trajectory", "force": "force_command"}
#: Topics whose acknowledgements bound the in-flight window (see Simulator._wait_acked).
ACKED_STREAMS = tuple(t for t in SIMULATOR_STREAMS if t != "/clock")
PARAMS = (
    *model_params(DEFAULTS),
    Param("robot_description", DEFAULTS["robot_description"], "URDF text instead of urdf_file."),
    Param("condition", DEFAULTS["condition"], "mixed: follow cylinder_trajectory; force: integrate "
          "force_command.", choices=tuple(CONDITION_INPUTS)),
    Param("state_rate_hz", DEFAULTS["state_rate_hz"], "Rate of the state topics (samples per sim second).",
          range=(1.0, 1.0e5)),
    Param("clock_rate_hz", DEFAULTS["clock_rate_hz"], "Rate of /clock in sim time (the first sample of each "
          "clock period and the last of each run); 0.0: every state sample.", range=(0.0, 1.0e5)),
    Param("physics_rate_hz", DEFAULTS["physics_rate_hz"], "Internal integration rate of the force condition "
          "(largest RK4 step = 1/physics_rate_hz).", range=(1.0, 1.0e6)),
    Param("real_time_factor", DEFAULTS["real_time_factor"], "Sim seconds per wall second; 0.0: as fast as the "
          "subscribers take it.", range=(0.0, 1.0e3)),
    Param("spin_wait_s", DEFAULTS["spin_wait_s"], "Real-time pacing: sleep until this long before each "
          "sample's wall-clock deadline, then busy-wait the rest (s).", range=(0.0, 1.0)),
    Param("wait_for_subscribers", DEFAULTS["wait_for_subscribers"], "Stream a run only once every state topic "
          "has this many reliable subscribers, all matched.", range=(0, 1000)),
    Param("subscriber_timeout_s", DEFAULTS["subscriber_timeout_s"], "Longest wait for those subscribers (s).",
          range=(0.0, 3600.0)),
    Param("inflight_window", DEFAULTS["inflight_window"], "Samples published between waits for every "
          "subscriber's acknowledgement; 0: no waits (keep_all reliable only).", range=(0, 1000000)),
    Param("ack_timeout_s", DEFAULTS["ack_timeout_s"], "Longest wait for acknowledgements (s) before a warning.",
          range=(0.0, 3600.0)),
)


class RunStream:
    """The messages of one computed run, serialized vectorised (:mod:`excavator_ros.io.cdr`) and published
    as CDR bytes.

    Per topic, one template message (names, frame ids: :func:`_fixed_fields`) with sentinels in its number
    slots gives the byte layout (:func:`excavator_ros.io.cdr.layout`); the rows of ``CHUNK_SAMPLES``
    samples at a time are then written by numpy from the result's columns (:func:`_columns`) into one
    buffer per topic, allocated once per run, and each row is published as bytes. Chunks are written as
    the stream reaches them, so a long run never holds all its bytes at once, and streaming allocates
    nothing but the bytes of the message being sent.
    """

    def __init__(self, arm, result: pipeline.DigResult, start_time: float, clock_rate_hz: float = 0.0) -> None:
        self.t = start_time + (result.t - result.t[0])
        self.clock_mask = clock_samples(result.t, clock_rate_hz)
        ns = np.rint(self.t * 1e9).astype(np.int64)
        self._sec, self._nanosec = np.divmod(ns, 1_000_000_000)
        self.size = result.t.size
        self._columns = _columns(arm, result)
        fixed = _fixed_fields(arm)
        self._layouts = {topic: cdr.layout(TOPICS[topic].msgtype, fixed[topic],
                                           {path: np.shape(v)[1] if np.ndim(v) == 2 else 0 for path, v in cols.items()})
                         for topic, cols in self._columns.items()}
        # one buffer per topic for the whole run, refilled chunk by chunk (no allocation while streaming)
        self._rows = {topic: layout.blank(min(CHUNK_SAMPLES, self.size)) for topic, layout in self._layouts.items()}
        self._chunk_start = -1
        self._chunk: list[tuple[object, np.ndarray]] = []

    def serialize(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """The CDR rows of samples ``start:stop`` (at most CHUNK_SAMPLES) for every stream topic, written into
        the run's buffers: valid until the next call."""
        sec, nanosec = self._sec[start:stop], self._nanosec[start:stop]
        out = {}
        for topic, layout in self._layouts.items():
            rows = self._rows[topic]
            n = layout.fill(rows, sec, nanosec, {path: v[start:stop] for path, v in self._columns[topic].items()})
            out[topic] = rows[:n]
        return out

    def publish(self, i: int, publishers: dict) -> bool:
        """Publish sample ``i``: /clock first (if ``clock_mask[i]``), then every state topic
        (SIMULATOR_STREAMS order); True when /clock was published."""
        start = i - i % CHUNK_SAMPLES
        if start != self._chunk_start:
            rows = self.serialize(start, min(start + CHUNK_SAMPLES, self.size))
            self._chunk = [(publishers[topic], rows[topic]) for topic in SIMULATOR_STREAMS]
            self._chunk_start = start
        row = i - start
        clock = bool(self.clock_mask[i])
        for publisher, rows in self._chunk[0 if clock else 1:]:
            publisher.publish(rows[row].tobytes())
        return clock


def lateness_summary_ms(lateness_s: np.ndarray) -> dict[str, float]:
    """p50, p99 and max of how late each sample's publishing began after its wall-clock deadline (ms)."""
    p50, p99 = np.percentile(lateness_s, (50.0, 99.0)) * 1e3
    return {"p50": round(float(p50), 4), "p99": round(float(p99), 4), "max": round(float(lateness_s.max()) * 1e3, 4)}


#: Samples serialized at once by RunStream (bounds the bytes held; about 1 kB per sample for all topics).
CHUNK_SAMPLES = 1024


def _columns(arm, result: pipeline.DigResult) -> dict[str, dict[str, np.ndarray]]:
    """Topic -> {message field path: (N,) scalar or (N, k) sequence values} of a run (module docstring)."""
    power_channels = {"position": np.column_stack((result.cylinder_energy, result.energy)),
                      "effort": np.column_stack((result.power, result.total_power))}
    phi = result.q.sum(axis=-1)
    quaternion = pitch_quaternion(phi)
    out = {
        "/clock": {},
        "joint_states": {"position": result.q, "velocity": result.qd, "effort": result.tau},
        "cylinder_states": {"position": result.c, "velocity": result.cd, "effort": result.cylinder_force},
        "cylinder_power": power_channels,
        "bucket_tip": {"pose.position.x": result.tip_xz[:, 0], "pose.position.z": result.tip_xz[:, 1],
                       "pose.orientation.y": quaternion[:, 1], "pose.orientation.w": quaternion[:, 3]},
        "digging_force": {"wrench.force.x": result.digging_force_xz[:, 0],
                          "wrench.force.z": result.digging_force_xz[:, 1]},
        "bucket_load": {"wrench.force.x": result.bucket_load_xz[:, 0],
                        "wrench.force.z": result.bucket_load_xz[:, 1]},
    }
    rotation = kinematics.transforms(arm, result.q)[..., :3, :3]          # (N, 3 bodies, 3, 3)
    for body, (pin, topic) in enumerate(PIN_TOPICS.items()):
        wrench = result.pin_force[pin]                                      # (N, 6) base_link axes
        to_body = rotation[:, body]                                         # R^T: into the body frame
        force = np.einsum("nji,nj->ni", to_body, wrench[:, :3])
        torque = np.einsum("nji,nj->ni", to_body, wrench[:, 3:])
        out[topic] = {f"wrench.{part}.{axis}": values[:, k] for part, values in (("force", force), ("torque", torque))
                      for k, axis in enumerate("xyz")}
    return out


def _fixed_fields(arm) -> dict[str, dict[str, object]]:
    """Topic -> {field path: value} of the fields that are the same in every sample (names, frames)."""
    out = {"/clock": {}}
    for topic, names in (("joint_states", arm.joint_names), ("cylinder_states", arm.cylinder_names),
                         ("cylinder_power", (*arm.cylinder_names, POWER_TOTAL))):
        out[topic] = {"name": list(names)}
    for topic in ("bucket_tip", "digging_force", "bucket_load"):
        out[topic] = {"header.frame_id": BASE_FRAME}
    for body, topic in zip(arm.link_names, PIN_TOPICS.values()):
        out[topic] = {"header.frame_id": body}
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
                        "condition": self.condition, "rejected": 0}
        self._published_samples = 0      # samples streamed since start: one message per state topic each
        self._published_clock = 0        # /clock messages since start (clock_rate_hz)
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
        force_at = conditions.piecewise_linear(data["t"], data["effort"], f"{self.input_topic}.effort")
        forced = conditions.force(self.arm, t, force_at, q0, qd0, conditions.SoilCoupledLoad(self.arm),
                                  dt=1.0 / self.p["physics_rate_hz"])
        return pipeline.mixed_from_cylinders(self.arm, forced.t, forced.c, forced.cd, forced.cdd,
                                             condition="force")

    # ------------------------------------------------------------------------------- run control
    def _start(self, result: pipeline.DigResult) -> None:
        """Abort the running run (if any) and stream ``result`` as the next run, in the worker thread."""
        self._halt()
        stream = RunStream(self.arm, result, self._next_time, self.p["clock_rate_hz"])
        self._update(state="running", run=self._status["run"] + 1, samples=stream.size, sent=0, error=None,
                     lateness_ms=None)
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
        while short := self._unready_streams(wanted):
            if stop.wait(0.02):
                return False
            if time.monotonic() > deadline:
                self._update(state="error", error=f"wait_for_subscribers: fewer than {wanted} reliable matched "
                             f"subscribers on {', '.join(short)} after {self.p['subscriber_timeout_s']} s")
                self.get_logger().error(self._status["error"])
                return False
        return True

    def _unready_streams(self, wanted: int) -> list[str]:
        """Stream topics without ``wanted`` reliable subscribers that this node's writer has matched.

        Only reliable readers count (the ones that must get every sample): the best-effort /clock readers of
        use_sim_time nodes (rclpy's TimeSource) must not stand in for a recorder that is not matched yet.
        A discovered subscriber is matched by the writer in the same discovery step, so the writer's
        matched count must also cover every discovered compatible (volatile) subscriber.
        """
        if wanted <= 0:
            return []
        short = []
        for topic, pub in self.streams.items():
            compatible = [info for info in self.get_subscriptions_info_by_topic(pub.topic_name)
                          if info.qos_profile.durability == DurabilityPolicy.VOLATILE]
            reliable = sum(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE for info in compatible)
            if reliable < wanted or pub.get_subscription_count() < len(compatible):
                short.append(topic)
        return short

    def _stream(self, stream: RunStream, stop: threading.Event) -> None:
        rtf, window = self.p["real_time_factor"], self.p["inflight_window"]
        period = 1.0 / self.p["state_rate_hz"]
        # Everything alive now (modules, the model, this run's arrays) leaves the cyclic collector's
        # reach: a full collection then scans only what the stream allocates, instead of pausing the
        # process for tens of ms (measured: 39 ms for the ~75k objects of a started node).
        gc.freeze()
        lateness = np.zeros(stream.size) if rtf > 0.0 else None
        wall_start = time.perf_counter()
        for i in range(stream.size):
            if rtf > 0.0:
                deadline = wall_start + (stream.t[i] - stream.t[0]) / rtf
                if wait_until(deadline, stop, self.p["spin_wait_s"]):
                    break
                lateness[i] = time.perf_counter() - deadline
            elif stop.is_set():
                break
            if not self.context.ok():
                return
            try:
                clock = stream.publish(i, self.streams)
            except Exception as exc:       # rclpy RCLError: e.g. a full writer history blocked > max_blocking_time
                self._update(state="error", error=f"sample {i}: publish failed ({' '.join(str(exc).split())}): "
                             f"a reliable subscriber stopped acknowledging")
                self.get_logger().error(self._status["error"])
                return
            with self._lock:
                self._published_samples += 1
                self._published_clock += clock
                self._status["sent"] = i + 1
                self._status["sim_time"] = stream.t[i]
            self._next_time = stream.t[i] + period
            if window and (i + 1) % window == 0:
                self._wait_acked(stop)
        else:
            late = {} if lateness is None else {"lateness_ms": lateness_summary_ms(lateness)}
            self._update(state="complete", **late)
            self.get_logger().info(f"run {self._status['run']} complete: {stream.size} samples streamed in "
                                   f"{time.perf_counter() - wall_start:.2f} s wall"
                                   + (f", lateness {late['lateness_ms']} ms" if late else ""))

    def _wait_acked(self, stop: threading.Event) -> None:
        """Block until every matched subscriber acknowledged everything published on the state topics.

        /clock is left out: every use_sim_time node reads it best effort (rclpy's TimeSource). Readers
        acknowledge in reply to the writer's periodic heartbeat, so each wait takes up to that period
        (Fast DDS default 3 s; 10 ms with config/fastdds_profiles.xml): hence ``inflight_window`` 0 (off).
        The wait cannot overlap the stream: rclpy's ``wait_for_all_acked`` holds the GIL while it blocks.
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
            status["published"] = {**dict.fromkeys(SIMULATOR_STREAMS, self._published_samples),
                                   "/clock": self._published_clock}
        self._status_pub.publish(String(data=json_status(**status)))

    def destroy_node(self) -> None:
        self._halt()
        final_log(self, f"stopped; published {self._published_samples} messages on each of "
                        f"{', '.join(ACKED_STREAMS)} and {self._published_clock} on /clock")
        super().destroy_node()


main = node_main(NODE_NAME, __doc__, PARAMS, Simulator)


if __name__ == "__main__":
    raise SystemExit(main())
