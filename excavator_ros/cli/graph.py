"""The one launcher of the excavator node graph: separate processes on a private ROS domain.

Used by ``excavator dig`` / ``study`` and by the process-level tests (test/ros/).

:class:`ProcessGraph`
    leases an unused ``ROS_DOMAIN_ID`` (:class:`DomainLease`: one ``flock``-ed file per id under
    ``$TMPDIR/excavator_ros_domains``, so parallel runs and pytest-xdist workers never share a domain),
    sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``FASTDDS_DEFAULT_PROFILES_FILE`` (the package's
    config/fastdds_profiles.xml: 10 ms writer heartbeats instead of Fast DDS's 3 s, so acknowledgements of
    reliable streams come within ~10 ms; a value already in the environment is kept), starts each node as
    ``python -m excavator_ros.nodes.<executable> --ros-args --params-file <file> [-r __ns:=...]`` with its
    stdout/stderr in ``<log_dir>/<name>.log``, waits for conditions with deadlines while watching for a
    child that died (:class:`GraphError` naming the node, its exit code and the last line of its log), and
    stops the graph node by node (last started first) with SIGINT, then SIGKILL after a timeout,
    returning every exit code.

:class:`Probe`
    an rclpy node of the launching process on the graph's domain (own context, no signal handlers, spun by
    an EventsExecutor in a background thread): collects messages, waits for them with deadlines, publishes
    (e.g. a latched ``force_command``).

:func:`run_dig`
    one dig end to end, in this order: bag_recorder, simulator (``wait_for_subscribers`` 1) and, for the
    mixed condition, ik_solver are started at once; once the recorder reports (``recorder_status``) a
    matched publisher on every simulator stream, the optional ``attach`` context is entered (the bench
    attaches its observers there), then the run's trigger: trajectory_generator, and for the force condition
    a latched ``force_command`` from the probe. It waits for ``run_status`` ``complete``, then for the
    recorder to have written every message the simulator published and the run's latched inputs, leaves
    ``attach``, then stops the graph and returns a :class:`DigRun`. Parameters are written to a YAML params file (typed:
    floats stay floats). The same start-up order serves ``excavator dig``, the tests and bench/ros_bench.py.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

DISCOVERY_RANGE = "LOCALHOST"
#: Domain ids leased (0 is everybody's default; 101 is the highest safe id with default ports).
DOMAIN_IDS = range(1, 102)
LOCK_DIR_NAME = "excavator_ros_domains"
POLL_S = 0.05
#: Pause between one node's exit and the next node's SIGINT in :meth:`ProcessGraph.stop` (s).
STOP_SETTLE_S = 0.05
#: Longest wait of a Probe for stopped nodes to leave its view of the graph before it closes (s).
DEPARTURE_WAIT_S = 5.0
NODE_EXECUTABLES = ("simulator", "trajectory_generator", "ik_solver", "bag_recorder")
FASTDDS_PROFILES_ENV = "FASTDDS_DEFAULT_PROFILES_FILE"
FASTDDS_PROFILES_FILE = "fastdds_profiles.xml"


class GraphError(RuntimeError):
    """The graph failed: a node died, or a condition was not met before its deadline (one line)."""


def dds_profile_env() -> dict[str, str]:
    """``{FASTDDS_DEFAULT_PROFILES_FILE: path}`` of the package's config/fastdds_profiles.xml (the
    variable's own value if set; nothing if the file is not installed)."""
    from excavator_ros.model.config import find_data_file
    path = find_data_file(FASTDDS_PROFILES_ENV, "config", FASTDDS_PROFILES_FILE)
    return {FASTDDS_PROFILES_ENV: str(path)} if path.is_file() else {}


# ------------------------------------------------------------------------------------ domain lease
class DomainLease:
    """An exclusive ROS_DOMAIN_ID for this process until :meth:`release` (or process exit)."""

    def __init__(self, lock_dir: Path | None = None) -> None:
        lock_dir = lock_dir or Path(tempfile.gettempdir()) / LOCK_DIR_NAME
        lock_dir.mkdir(parents=True, exist_ok=True)
        ids = list(DOMAIN_IDS)
        start = os.getpid() % len(ids)          # spread concurrent launchers over the range
        for domain_id in ids[start:] + ids[:start]:
            handle = open(lock_dir / f"{domain_id}.lock", "a+")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            self.domain_id, self._handle = domain_id, handle
            return
        raise GraphError(f"ROS_DOMAIN_ID: all of {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} are leased "
                         f"(lock files in {lock_dir})")

    def release(self) -> None:
        if self._handle is not None:
            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None


# ------------------------------------------------------------------------------------------ graph
@dataclass
class NodeProcess:
    """One started node."""

    name: str
    executable: str
    popen: subprocess.Popen
    log_path: Path

    def last_log_line(self) -> str:
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return lines[-1].strip() if lines else ""


class ProcessGraph:
    """Node processes on one leased ROS domain (see module doc). Use as a context manager."""

    def __init__(self, log_dir: str | Path, namespace: str = "") -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.namespace = namespace
        self.lease = DomainLease()
        self.domain_id = self.lease.domain_id
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                        ROS_AUTOMATIC_DISCOVERY_RANGE=DISCOVERY_RANGE, PYTHONUNBUFFERED="1",
                        **dds_profile_env())
        self.nodes: dict[str, NodeProcess] = {}
        self.exit_codes: dict[str, int] = {}

    def __enter__(self) -> ProcessGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def command(self, executable: str, name: str, params_file: Path, ros_args: Sequence[str] = ()) -> list[str]:
        cmd = [sys.executable, "-m", f"excavator_ros.nodes.{executable}", "--ros-args",
               "--params-file", str(params_file)]
        if name != executable:
            cmd += ["-r", f"__node:={name}"]
        if self.namespace:
            cmd += ["-r", f"__ns:={self.namespace}"]
        return cmd + list(ros_args)

    def start(self, executable: str, params: Mapping[str, Any] | None = None, name: str | None = None,
              ros_args: Sequence[str] = ()) -> NodeProcess:
        """Start ``excavator_ros.nodes.<executable>`` with ``params`` (written to a params file)."""
        if executable not in NODE_EXECUTABLES:
            raise GraphError(f"executable {executable!r}: unknown, expected one of {', '.join(NODE_EXECUTABLES)}")
        name = name or executable
        if name in self.nodes:
            raise GraphError(f"node {name}: already started")
        params_file = self.log_dir / f"{name}.params.yaml"
        params_file.write_text(yaml.safe_dump({f"/**/{name}": {"ros__parameters": dict(params or {})}}))
        log_path = self.log_dir / f"{name}.log"
        with log_path.open("wb") as log:
            # own process group: a terminal's Ctrl-C reaches the launcher only, which then stops the
            # nodes in order (stop); all at once they can deadlock in Fast DDS
            popen = subprocess.Popen(self.command(executable, name, params_file, ros_args), env=self.env,
                                     stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     process_group=0)
        node = NodeProcess(name, executable, popen, log_path)
        self.nodes[name] = node
        return node

    def check_alive(self) -> None:
        """GraphError naming the first node that exited (with its exit code and last log line)."""
        for node in self.nodes.values():
            code = node.popen.poll()
            if code is not None and node.name not in self.exit_codes:
                self.exit_codes[node.name] = code
                raise GraphError(f"node {node.name} exited with code {code}: {node.last_log_line()} "
                                 f"(log: {node.log_path})")

    def wait_until(self, condition: Callable[[], Any], timeout_s: float, what: str) -> Any:
        """Poll ``condition`` until it returns a truthy value (returned), a node dies, or the deadline."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = condition()
            if value:
                return value
            self.check_alive()
            if time.monotonic() > deadline:
                raise GraphError(f"timed out after {timeout_s:g} s waiting for {what}")
            time.sleep(POLL_S)

    def stop(self, timeout_s: float = 15.0) -> dict[str, int]:
        """Stop the running nodes one at a time, last started first: SIGINT, wait for the exit (SIGKILL
        after ``timeout_s``, after SIGUSR1, which makes a node write the stack of each of its threads to
        its log: where it hung), then STOP_SETTLE_S before the next; exit codes by name.

        One at a time because Fast DDS 3.2 can deadlock when a participant is destroyed while it
        processes the removal of a remote one (seen here: the destroying thread spins in
        ``DomainParticipant::set_listener`` while the discovery thread waits in
        ``on_writer_discovery`` for a mutex; docs/topics.md, "Stopping"). Stopped in sequence, each node
        goes while the others are idle, and they handle its removal before their own turn."""
        running = [n for n in reversed(self.nodes.values()) if n.popen.poll() is None]
        for index, node in enumerate(running):
            node.popen.send_signal(signal.SIGINT)
            try:
                node.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                node.popen.send_signal(signal.SIGUSR1)     # the node dumps every thread's stack to its log
                time.sleep(STACK_DUMP_WAIT_S)
                node.popen.kill()
                node.popen.wait()
            if index + 1 < len(running):
                time.sleep(STOP_SETTLE_S)
        for node in self.nodes.values():
            self.exit_codes.setdefault(node.name, node.popen.wait())
        return dict(self.exit_codes)

    def kill(self, name: str) -> int:
        """SIGKILL one node (crash tests); its exit code."""
        node = self.nodes[name]
        node.popen.kill()
        self.exit_codes[name] = node.popen.wait()
        return self.exit_codes[name]

    def close(self) -> None:
        try:
            self.stop()
        finally:
            self.lease.release()


# ------------------------------------------------------------------------------------------ probe
class Probe:
    """An rclpy node of this process on ``domain_id`` (see module doc). Use as a context manager."""

    def __init__(self, domain_id: int, name: str = "excavator_probe", namespace: str = "") -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from excavator_ros.nodes.common import make_executor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = DISCOVERY_RANGE
        for key, value in dds_profile_env().items():   # read by Fast DDS at this process's first participant
            os.environ.setdefault(key, value)
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, namespace=namespace or None, context=self.context)
        self.messages: dict[str, list] = defaultdict(list)
        self._executor = make_executor(self.context)
        self._executor.add_node(self.node)
        self._lock = threading.Lock()
        self._publishers: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._spin, name="probe-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            while self.context.ok():
                self._executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def subscribe(self, topic: str, msg_type: type | None = None, qos=None) -> list:
        """Collect every message of ``topic`` (default type and QoS from the topic table) into a list."""
        from excavator_ros.nodes.common import TOPICS
        spec = TOPICS.get(topic)
        msg_type = msg_type or spec.msg_class
        qos = qos or spec.qos
        store = self.messages[topic]
        with self._lock:
            self.node.create_subscription(msg_type, topic, store.append, qos)
        return store

    def publish(self, topic: str, msg, qos=None) -> None:
        """Publish ``msg`` on ``topic`` (QoS from the topic table unless given; the publisher is kept, so a
        latched message stays available to late joiners)."""
        from excavator_ros.nodes.common import TOPICS
        with self._lock:
            if topic not in self._publishers:
                self._publishers[topic] = self.node.create_publisher(type(msg), topic, qos or TOPICS[topic].qos)
        self._publishers[topic].publish(msg)

    def status(self, topic: str) -> dict | None:
        """The last JSON status (run_status / recorder_status) received on ``topic``, parsed."""
        store = self.messages.get(topic)
        return json.loads(store[-1].data) if store else None

    def wait_departed(self, names: Sequence[str], timeout_s: float = DEPARTURE_WAIT_S) -> bool:
        """Wait until no node called one of ``names`` is left in this probe's view of the graph, then
        STOP_SETTLE_S more (a participant's own removal follows its nodes'), at most ``timeout_s`` in
        all; True if they left. Before :meth:`close` after stopping nodes: Fast DDS 3.2 can deadlock when
        a participant is destroyed while it handles a remote one's removal (:meth:`ProcessGraph.stop`)."""
        end = time.monotonic() + timeout_s
        while set(names) & set(self.node.get_node_names()):
            if time.monotonic() > end:
                return False
            time.sleep(POLL_S)
        time.sleep(STOP_SETTLE_S)
        return True

    def close(self) -> None:
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)
        self.node.destroy_node()


# ------------------------------------------------------------------------------------------ a dig
@dataclass
class DigRun:
    """A finished dig through the graph."""

    bag: Path
    run_status: dict
    recorder_status: dict
    exit_codes: dict[str, int]
    log_dir: Path
    domain_id: int


#: How long a node that did not stop gets to write its stacks (SIGUSR1) before SIGKILL (s).
STACK_DUMP_WAIT_S = 0.5


def stream_topics_resolved(namespace: str) -> list[str]:
    """The simulator's stream topics as the recorder names them (resolved in ``namespace``)."""
    from excavator_ros.io.topics import SIMULATOR_STREAMS
    prefix = namespace.rstrip("/")
    return [t if t.startswith("/") else f"{prefix}/{t}" for t in SIMULATOR_STREAMS]


def run_dig(bag: str | Path, log_dir: str | Path, *, condition: str = "mixed", profile: str = "",
            duration_s: float = 0.0, path_file: str | Path | None = None, config_file: str | Path | None = None,
            state_rate_hz: float | None = None, path_rate_hz: float | None = None, real_time_factor: float = 0.0,
            force_command=None, metadata: Mapping[str, Any] | None = None, namespace: str = "",
            timeout_s: float = 120.0, startup_timeout_s: float = 120.0,
            simulator_params: Mapping[str, Any] | None = None, recorder_params: Mapping[str, Any] | None = None,
            graph: ProcessGraph | None = None,
            attach: Callable[[ProcessGraph, Probe], contextlib.AbstractContextManager] | None = None) -> DigRun:
    """One dig through the node graph into the new bag folder ``bag`` (see module doc).

    ``force_command``: for ``condition="force"``, the trajectory_msgs/JointTrajectory to publish (e.g.
    :func:`excavator_ros.nodes.common.force_command_message`). ``path_rate_hz``: samples per second of the
    commanded path (None: the config's). ``metadata`` goes to the bag's custom_data.
    ``simulator_params`` / ``recorder_params``: extra parameters of those nodes. ``graph``: an open
    ProcessGraph to start the nodes in (its namespace is used; its owner closes it; default: a new one on
    ``log_dir`` and ``namespace``).
    ``attach(graph, probe)``: a context manager (e.g. the bench's observers), entered once the recorder
    matched every simulator stream, just before the trigger, and exited once the recorder has written
    everything, before the nodes are stopped (or when a wait fails). Raises GraphError (one line) if a node dies or a deadline passes; the nodes are stopped and the
    bag closed in every case.
    """
    bag = Path(bag)
    if bag.exists():
        raise GraphError(f"bag {bag}: already exists; refusing to overwrite it")
    if condition == "force" and force_command is None:
        raise GraphError("condition force: needs a force_command trajectory")
    config = {"config_file": str(config_file)} if config_file else {}
    sim = dict(config, condition=condition, real_time_factor=float(real_time_factor), wait_for_subscribers=1,
               **({"state_rate_hz": float(state_rate_hz)} if state_rate_hz else {}), **(simulator_params or {}))
    path_params = dict(config, profile=profile or "", duration=float(duration_s or 0.0),
                       path_file=str(path_file or ""), sample_rate_hz=float(path_rate_hz or 0.0))
    inputs = ["bucket_tip_path", "force_command" if condition == "force" else "cylinder_trajectory"]
    with contextlib.ExitStack() as stack:
        nodes = graph or stack.enter_context(ProcessGraph(log_dir, namespace))
        resolved_ns = nodes.namespace or "/"
        probe = stack.enter_context(Probe(nodes.domain_id, namespace=nodes.namespace))
        stack.callback(nodes.stop)            # also when a wait below fails: the bag is closed
        probe.subscribe("run_status")
        probe.subscribe("recorder_status")
        nodes.start("bag_recorder", {"bag_path": str(bag.absolute()), "stamp_clock": "recorded_clock",
                                     "metadata_json": json.dumps(dict(metadata or {})), **(recorder_params or {})})
        nodes.start("simulator", sim)
        if condition == "mixed":
            nodes.start("ik_solver", config)          # stamps its output with the path's: no clock needed
        streams = stream_topics_resolved(resolved_ns)
        nodes.wait_until(lambda: matched(probe.status("recorder_status"), streams), startup_timeout_s,
                         "the recorder to match every simulator stream")
        with attach(nodes, probe) if attach is not None else contextlib.nullcontext():
            nodes.start("trajectory_generator", dict(path_params, use_sim_time=True))
            if condition == "force":
                probe.publish("force_command", force_command)
            status = nodes.wait_until(lambda: finished_status(probe.status("run_status")), timeout_s,
                                      "run_status complete")
            if status["state"] == "error":
                raise GraphError(f"simulator: {status.get('error', 'run failed')}")
            nodes.wait_until(lambda: recorded_all(probe.status("recorder_status"), status, resolved_ns, inputs),
                             startup_timeout_s, "the recorder to write every published message")
            recorder = probe.status("recorder_status")
        codes = nodes.stop()
        probe.wait_departed(list(nodes.nodes))
    bad = {name: code for name, code in codes.items() if code != 0}
    if bad:
        raise GraphError(f"nodes exited with non-zero codes {bad} (logs in {log_dir})")
    return DigRun(bag, status, recorder, codes, Path(log_dir), nodes.domain_id)


def matched(recorder: dict | None, topics: Sequence[str]) -> bool:
    """The recorder (its ``recorder_status``) has matched a publisher on each of ``topics``."""
    return recorder is not None and all(recorder["matched"].get(t, 0) >= 1 for t in topics)


def finished_status(status: dict | None) -> dict | None:
    """run_status once a run completed or the input was rejected, else None."""
    done = status is not None and (status["state"] == "error" or status["state"] == "complete" and status["run"] >= 1)
    return status if done else None


def recorded_all(recorder: dict | None, run_status: dict, namespace: str, inputs: Sequence[str] = ()) -> bool:
    """Every stream message the simulator published (``run_status["published"]``), and the latched
    ``inputs`` of the run, are in the bag (``recorder_status["counts"]``)."""
    if not recorder:
        return False
    from excavator_ros.io.topics import SIMULATOR_STREAMS
    counts = recorder["counts"]
    resolved = dict(zip(SIMULATOR_STREAMS, stream_topics_resolved(namespace)))
    prefix = namespace.rstrip("/")
    return all(counts.get(resolved[t], 0) >= n for t, n in run_status["published"].items() if t in resolved) \
        and all(counts.get(f"{prefix}/{t}", 0) >= 1 for t in inputs)
