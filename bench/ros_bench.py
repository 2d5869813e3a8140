"""ROS benchmarks (issue 6): the node graph at full speed and in real time, each beside bare rclpy.

Throughput (real_time_factor 0, states at 100 Hz and 1 kHz, the standard dig)
    The graph of excavator_ros.cli.graph (simulator, trajectory_generator, ik_solver, bag_recorder, each
    its own process on an isolated ROS domain) plus bench/probe.py. From the probe's wall-clock receipt
    times: RTF = sim duration / (bag complete - first joint_states), where "bag complete" is the receipt
    of the first recorder_status whose counts hold every message run_status says was published (the
    recorder's status_period_s is set to RECORDER_STATUS_PERIOD_S for this), messages/s into the bag =
    messages of the simulator streams in the bag / the same wall time, first-state latency = first
    joint_states - launch of the graph. bag_messages_lost = published (run_status counts) - in the bag.
    ``recorder_lag_s_*``: bag complete - run_status complete (how far the bag trails the simulator).
    Peer: bench/ros_peer.py, one publisher process and one raw EventsExecutor subscriber process, the same
    topics, types and number of messages, reliable keep_all, published as pre-serialized bytes as the
    simulator publishes them (the middleware ceiling, ``bare_rclpy_*``); and the same with message objects
    (``bare_rclpy_objects_*``: what a plain rclpy node reaches). ``ros_rtf_1khz_clock_every_sample``: the
    top-rate dig again with the simulator's ``clock_rate_hz`` 0 (/clock on every sample instead of at the
    default 100 Hz of sim time), i.e. what a full-rate sim clock costs the use_sim_time nodes.

Real time (real_time_factor 1.0)
    The probe records ``time.monotonic()`` at the receipt of every joint_states message; the jitter of a
    period is |t[i+1] - t[i] - 1/rate|, reported as p50 and p99 in ms (all periods of the run). Peer:
    bench/ros_peer.py paced by absolute wall-clock deadlines, measured by the same computation. Beside it
    ``simulator_lateness_{p50,p99,max}_ms_*``: the simulator's own report (run_status ``lateness_ms``) of
    how late each sample's publishing began after its deadline, the source's share of that jitter. The
    recorder keeps its default status_period_s here (the 5 ms of the throughput runs would make it and
    the probe, which parses every recorder_status, busier than in a user's graph). In the throughput and
    memory runs the probe unsubscribes joint_states after the first message: it then neither competes
    for the two cores nor is a second reader the simulator sends every state to.

Memory
    The simulator's RSS (psutil, every RSS_PERIOD_S) sampled while it streams a long dig as fast as it can;
    growth per sim-hour = least-squares slope of RSS against sim time (sim time of a sample: linear
    between the probe's first state and run_status complete). One run may last at most the config's
    digging.max_duration_s (600 s: a one-hour run would also need ~0.6 GB for its vectorised arrays), so
    the full run streams that longest run and --quick/--smoke less; the slope is scaled to a sim-hour
    (``rss_extrapolated`` and ``rss_sim_s`` in the JSON say so).
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psutil

from bench import probe
from bench.harness import ratio
from excavator_ros.cli import graph
from excavator_ros.io import bags
from excavator_ros.model.config import load_config

REPO_ROOT = Path(__file__).resolve().parent.parent
#: Period of the simulator RSS samples of the memory figure (s).
RSS_PERIOD_S = 0.01
#: The recorder's status_period_s in the throughput and memory runs: the resolution of "bag complete" (s).
#: The real-time (jitter) runs keep the node's default, as a user's graph runs.
RECORDER_STATUS_PERIOD_S = 0.005


@dataclass(frozen=True)
class RosSettings:
    repeats: int                   # real-time (jitter) runs and the /clock-every-sample runs
    throughput_repeats: int        # RTF runs: a 7.5 s dig at 100 Hz streams in ~0.1 s, so one stall of
                                   # the shared host moves a single run by half; more runs, steadier median
    dig_duration_s: float          # throughput and jitter runs
    rates_hz: tuple[float, ...]
    memory_sim_s: float            # sim time streamed for the RSS figure
    memory_rate_hz: float
    deadline_s: float


#: The longest single run the config allows (digging.max_duration_s): the full memory run streams it.
LONGEST_RUN_S = load_config().digging.max_duration_s
FULL = RosSettings(repeats=3, throughput_repeats=5, dig_duration_s=7.5, rates_hz=(100.0, 1000.0),
                   memory_sim_s=LONGEST_RUN_S, memory_rate_hz=100.0, deadline_s=1800.0)
QUICK = RosSettings(repeats=1, throughput_repeats=1, dig_duration_s=1.0, rates_hz=(100.0, 1000.0),
                    memory_sim_s=60.0, memory_rate_hz=100.0, deadline_s=600.0)
SMOKE = RosSettings(repeats=1, throughput_repeats=1, dig_duration_s=0.5, rates_hz=(100.0, 1000.0),
                    memory_sim_s=30.0, memory_rate_hz=100.0, deadline_s=600.0)


def jitter_ms(receipt_monotonic_s: list[float], rate_hz: float) -> tuple[float, float]:
    """(p50, p99) of |period - 1/rate| in ms over consecutive receipt times."""
    periods = np.diff(np.asarray(receipt_monotonic_s, dtype=float))
    if periods.size == 0:
        raise RuntimeError(f"the probe received {len(receipt_monotonic_s)} joint_states: no period to measure")
    deviation_ms = np.abs(periods - 1.0 / rate_hz) * 1e3
    return float(np.percentile(deviation_ms, 50)), float(np.percentile(deviation_ms, 99))


def bench_process(module: str, args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    """Start ``python -m bench.<module> args`` with the repo on its path and its output in ``log``."""
    env = {**env, "PYTHONPATH": os.pathsep.join(filter(None, (str(REPO_ROOT), env.get("PYTHONPATH"))))}
    with open(log, "wb") as out:
        return subprocess.Popen([sys.executable, "-m", f"bench.{module}", *args], cwd=REPO_ROOT, env=env,
                                stdout=out, stderr=subprocess.STDOUT)


def wait_all(processes: list[subprocess.Popen], deadline_s: float) -> None:
    """Wait for every process; kill the rest and raise RuntimeError after ``deadline_s``."""
    end = time.monotonic() + deadline_s
    try:
        for process in processes:
            process.wait(timeout=max(0.0, end - time.monotonic()))
    except subprocess.TimeoutExpired:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait()
        raise RuntimeError(f"benchmark processes still running after {deadline_s} s") from None


def run_peer(samples: int, rate_hz: float, paced: bool, env: dict[str, str], workdir: Path,
             deadline_s: float, objects: bool = False) -> dict[str, object]:
    """One bare rclpy publisher -> subscriber run (``objects``: message objects, else pre-serialized bytes);
    the figures it gives."""
    sub_json, pub_json, leave = workdir / "peer_sub.json", workdir / "peer_pub.json", workdir / "peer_sub.leave"
    common = ["--samples", str(samples), "--rate-hz", repr(rate_hz), "--deadline-s", repr(deadline_s)]
    launched = time.time()
    subscriber = bench_process("ros_peer", ["subscribe", *common, "--out", str(sub_json), "--leave", str(leave)],
                               env, workdir / "peer_sub.log")
    publisher = bench_process("ros_peer", ["publish", *common, *(["--paced"] if paced else []),
                                           *(["--objects"] if objects else []), "--out", str(pub_json)],
                              env, workdir / "peer_pub.log")
    # one process leaves the graph at a time (excavator_ros.cli.graph.ProcessGraph.stop): the subscriber
    # waits for ``leave``, created once the publisher has exited
    try:
        wait_all([publisher], deadline_s)
    finally:
        time.sleep(graph.STOP_SETTLE_S)
        leave.touch()
    wait_all([subscriber], deadline_s)
    sub, pub = json.loads(sub_json.read_text()), json.loads(pub_json.read_text())
    received = sum(sub["received"].values())
    wall_s = sub["last_wall_s"] - sub["first_wall_s"]     # first to last receipt, as for the graph
    p50, p99 = jitter_ms(sub["state_monotonic_s"], rate_hz)
    return {"msgs_per_s": received / wall_s, "rtf": (samples - 1) / rate_hz / wall_s,
            "lost": pub["published"] - received, "first_message_latency_s": sub["first_wall_s"] - launched,
            "jitter_p50_ms": p50, "jitter_p99_ms": p99}


@dataclass
class GraphRun:
    """What one run of the node graph measured (wall-clock times are ``time.time()``)."""

    rate_hz: float
    sim_s: float
    launched_wall_s: float
    first_state_wall_s: float
    complete_wall_s: float                 # run_status complete received
    bag_complete_wall_s: float             # the recorder_status showing every message in the bag
    state_monotonic_s: list[float]
    published: dict[str, int]
    in_bag: dict[str, int]
    rss: list[tuple[float, int]]          # (wall s, bytes) of the simulator while it streamed
    lateness_ms: dict[str, float] | None  # run_status lateness_ms of a real-time run (simulator's own)

    @property
    def stream_wall_s(self) -> float:
        return self.bag_complete_wall_s - self.first_state_wall_s

    @property
    def recorder_lag_s(self) -> float:
        return self.bag_complete_wall_s - self.complete_wall_s

    @property
    def lost(self) -> int:
        return sum(self.published.values()) - sum(self.in_bag.values())


def _final_status(statuses: list[dict]) -> dict:
    """The probe's run_status record of the end of the run (complete or error)."""
    for record in statuses:
        if record["status"].get("state") in probe.FINAL_STATES:
            return record
    raise RuntimeError("the probe saw no run_status complete/error")


def _bag_complete(seen: dict) -> float:
    if seen.get("bag_complete_wall_s") is None:
        raise RuntimeError("the probe saw no recorder_status holding every published message")
    return seen["bag_complete_wall_s"]


class RssSampler:
    """Samples a process's RSS every :data:`RSS_PERIOD_S` in a thread, from :meth:`start` to :meth:`stop`."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, int]] = []        # (time.time(), bytes)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, pid: int) -> None:
        process = psutil.Process(pid)

        def sample() -> None:
            while not self._stop.wait(RSS_PERIOD_S):
                try:
                    self.samples.append((time.time(), process.memory_info().rss))
                except psutil.NoSuchProcess:
                    return
        self._thread = threading.Thread(target=sample, name="rss-sampler", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def run_graph(workdir: Path, rate_hz: float, real_time_factor: float, duration_s: float, deadline_s: float,
              path_rate_hz: float = 0.0, sample_rss: bool = False, simulator_params: dict | None = None,
              every_state: bool = False) -> GraphRun:
    """One dig through the node graph (excavator_ros.cli.graph.run_dig: recorder, simulator, ik_solver,
    trajectory_generator) plus bench/probe.py, on a leased ROS domain; the figures of the run (module doc).
    ``every_state``: the probe records every joint_states receipt and the recorder keeps its default
    status period (the real-time runs); else the probe keeps only the first state and the recorder
    reports every RECORDER_STATUS_PERIOD_S.
    A failing run raises RuntimeError naming a copy of its logs (the work folder itself is removed)."""
    try:
        return _run_graph(workdir, rate_hz, real_time_factor, duration_s, deadline_s, path_rate_hz, sample_rss,
                          simulator_params, every_state)
    except (graph.GraphError, RuntimeError) as exc:
        kept = Path(tempfile.mkdtemp(prefix="bench_failed_"))
        shutil.copytree(workdir, kept, dirs_exist_ok=True, ignore=shutil.ignore_patterns("*.mcap", "*.db3"))
        raise RuntimeError(f"{' '.join(str(exc).split())} (logs kept in {kept})") from None


def _run_graph(workdir: Path, rate_hz: float, real_time_factor: float, duration_s: float, deadline_s: float,
               path_rate_hz: float, sample_rss: bool, simulator_params: dict | None,
               every_state: bool) -> GraphRun:
    bag, probe_json, ready = workdir / "bag", workdir / "probe.json", workdir / "probe.ready"
    matched = workdir / "probe.matched"
    rss = RssSampler()

    @contextlib.contextmanager
    def observe(nodes: graph.ProcessGraph, status: graph.Probe) -> Iterator[None]:
        """While the run streams (run_dig's ``attach``): the bench probe has matched joint_states before the
        trigger, RSS is sampled, and the nodes stop only once the probe has seen the end of the run."""
        nodes.wait_until(lambda: status.node.count_subscribers("joint_states") >= 2 and matched.exists(),
                         deadline_s, "the recorder and the bench probe to subscribe joint_states (matched)")
        if sample_rss:
            rss.start(nodes.nodes["simulator"].popen.pid)
        try:
            yield
            wait_all([timing], deadline_s)
        finally:
            rss.stop()

    with graph.ProcessGraph(workdir / "logs") as nodes:
        timing = bench_process("probe", ["--out", str(probe_json), "--ready", str(ready), "--matched", str(matched),
                                         "--deadline-s", repr(deadline_s),
                                         *([] if every_state else ["--first-state-only"])],
                               nodes.env, workdir / "probe.log")
        try:
            nodes.wait_until(lambda: ready.exists() or timing.poll() is not None, deadline_s, "the bench probe")
            launched = time.time()
            run = graph.run_dig(bag, workdir / "logs", duration_s=duration_s, state_rate_hz=rate_hz,
                                path_rate_hz=path_rate_hz, real_time_factor=real_time_factor, timeout_s=deadline_s,
                                startup_timeout_s=deadline_s, graph=nodes, attach=observe,
                                simulator_params=simulator_params,
                                recorder_params=None if every_state else {"status_period_s": RECORDER_STATUS_PERIOD_S})
        finally:
            if timing.poll() is None:
                timing.terminate()
                timing.wait()
    seen = json.loads(probe_json.read_text())
    counts = bags.bag_info(bag).counts
    final = run.run_status
    return GraphRun(rate_hz=rate_hz, sim_s=(final["samples"] - 1) / rate_hz, launched_wall_s=launched,
                    first_state_wall_s=seen["first_state_wall_s"],
                    complete_wall_s=_final_status(seen["statuses"])["wall_s"],
                    bag_complete_wall_s=_bag_complete(seen),
                    state_monotonic_s=seen["state_monotonic_s"], published=final["published"],
                    in_bag={t: counts.get(t, 0) for t in graph.stream_topics_resolved("/")}, rss=rss.samples,
                    lateness_ms=final.get("lateness_ms"))


def rate_tag(rate_hz: float) -> str:
    """100.0 -> '100hz', 1000.0 -> '1khz' (the suffix of the JSON keys)."""
    return f"{rate_hz / 1000:g}khz" if rate_hz >= 1000 else f"{rate_hz:g}hz"


def median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def throughput(settings: RosSettings) -> dict[str, object]:
    """RTF, messages/s into the bag, lost messages and first-state latency at real_time_factor 0, beside
    the bare rclpy peers carrying the same messages (module doc)."""
    figures: dict[str, object] = {}
    latencies, peer_latencies, lost, peer_lost = [], [], 0, 0
    for rate_hz in settings.rates_hz:
        tag = rate_tag(rate_hz)
        runs, peers, object_peers = [], [], []
        for _ in range(settings.throughput_repeats):
            with tempfile.TemporaryDirectory(prefix="bench_graph_") as workdir:
                runs.append(run_graph(Path(workdir), rate_hz, 0.0, settings.dig_duration_s, settings.deadline_s))
            samples = round(runs[-1].sim_s * rate_hz) + 1
            for objects, results in ((False, peers), (True, object_peers)):
                with tempfile.TemporaryDirectory(prefix="bench_peer_") as workdir, \
                        graph.ProcessGraph(Path(workdir) / "logs") as domain:
                    results.append(run_peer(samples, rate_hz, False, domain.env, Path(workdir), settings.deadline_s,
                                            objects=objects))
        latencies += [run.first_state_wall_s - run.launched_wall_s for run in runs]
        peer_latencies += [peer["first_message_latency_s"] for peer in peers]
        lost += sum(run.lost for run in runs)
        peer_lost += sum(peer["lost"] for peer in peers + object_peers)
        figures[f"ros_rtf_{tag}"] = median([run.sim_s / run.stream_wall_s for run in runs])
        figures[f"bare_rclpy_rtf_{tag}"] = median([peer["rtf"] for peer in peers])
        figures[f"bare_rclpy_objects_rtf_{tag}"] = median([peer["rtf"] for peer in object_peers])
        figures[f"ros_rtf_over_bare_rclpy_{tag}"] = ratio(figures[f"ros_rtf_{tag}"], figures[f"bare_rclpy_rtf_{tag}"])
        figures[f"pipeline_msgs_per_s_{tag}"] = median([sum(run.in_bag.values()) / run.stream_wall_s
                                                        for run in runs])
        figures[f"bare_rclpy_msgs_per_s_{tag}"] = median([peer["msgs_per_s"] for peer in peers])
        figures[f"bare_rclpy_objects_msgs_per_s_{tag}"] = median([peer["msgs_per_s"] for peer in object_peers])
        figures[f"bag_messages_lost_{tag}"] = sum(run.lost for run in runs)
        figures[f"recorder_lag_s_{tag}"] = median([run.recorder_lag_s for run in runs])
    top_rate = max(settings.rates_hz)
    top = rate_tag(top_rate)
    # the same top-rate dig with /clock on every sample (clock_rate_hz 0): what the /clock rate costs
    every = []
    for _ in range(settings.repeats):
        with tempfile.TemporaryDirectory(prefix="bench_graph_") as workdir:
            every.append(run_graph(Path(workdir), top_rate, 0.0, settings.dig_duration_s, settings.deadline_s,
                                   simulator_params={"clock_rate_hz": 0.0}))
    lost += sum(run.lost for run in every)
    figures[f"ros_rtf_{top}_clock_every_sample"] = median([run.sim_s / run.stream_wall_s for run in every])
    figures["pipeline_msgs_per_s"] = figures[f"pipeline_msgs_per_s_{top}"]
    figures["bare_rclpy_msgs_per_s"] = figures[f"bare_rclpy_msgs_per_s_{top}"]
    figures["pipeline_over_bare_rclpy"] = ratio(figures["pipeline_msgs_per_s"], figures["bare_rclpy_msgs_per_s"])
    figures["bag_messages_lost"] = lost
    figures["bare_rclpy_messages_lost"] = peer_lost
    figures["first_state_latency_s"] = median(latencies)
    figures["bare_rclpy_first_message_latency_s"] = median(peer_latencies)
    figures["first_state_latency_over_bare_rclpy"] = ratio(figures["first_state_latency_s"],
                                                           figures["bare_rclpy_first_message_latency_s"])
    return figures


def realtime(settings: RosSettings) -> dict[str, object]:
    """joint_states period jitter at real_time_factor 1.0 beside a paced bare rclpy publisher."""
    figures: dict[str, object] = {}
    for rate_hz in settings.rates_hz:
        tag = rate_tag(rate_hz)
        ours, peers, lateness = [], [], []
        for _ in range(settings.repeats):
            with tempfile.TemporaryDirectory(prefix="bench_graph_") as workdir:
                run = run_graph(Path(workdir), rate_hz, 1.0, settings.dig_duration_s, settings.deadline_s,
                                every_state=True)
            ours.append(jitter_ms(run.state_monotonic_s, rate_hz))
            lateness.append(run.lateness_ms)
            with tempfile.TemporaryDirectory(prefix="bench_peer_") as workdir, \
                    graph.ProcessGraph(Path(workdir) / "logs") as domain:
                peer = run_peer(round(run.sim_s * rate_hz) + 1, rate_hz, True, domain.env, Path(workdir),
                                settings.deadline_s)
            peers.append((peer["jitter_p50_ms"], peer["jitter_p99_ms"]))
        for index, quantile in enumerate(("p50", "p99")):
            figures[f"jitter_{quantile}_ms_{tag}"] = median([j[index] for j in ours])
            figures[f"bare_rclpy_jitter_{quantile}_ms_{tag}"] = median([j[index] for j in peers])
            figures[f"jitter_{quantile}_over_bare_rclpy_{tag}"] = ratio(
                figures[f"jitter_{quantile}_ms_{tag}"], figures[f"bare_rclpy_jitter_{quantile}_ms_{tag}"])
        for quantile in ("p50", "p99", "max"):         # the simulator's own share (run_status lateness_ms)
            figures[f"simulator_lateness_{quantile}_ms_{tag}"] = median([late[quantile] for late in lateness])
    return figures


def rss_growth_mb_per_sim_hour(run: GraphRun, warmup_fraction: float = 0.1) -> float:
    """Least-squares slope of the simulator's RSS against sim time while it streamed, after the first
    ``warmup_fraction`` of the run, in MB (1e6 bytes) per sim-hour. Sim time of a wall-clock instant:
    linear between the first state (0) and run_status complete (run.sim_s)."""
    wall, rss = np.array(run.rss, dtype=float).T
    sim = (wall - run.first_state_wall_s) / run.stream_wall_s * run.sim_s
    keep = (sim >= warmup_fraction * run.sim_s) & (sim <= run.sim_s)
    if keep.sum() < 2:
        raise RuntimeError(f"only {keep.sum()} RSS samples while the simulator streamed")
    return float(np.polyfit(sim[keep], rss[keep], 1)[0] * 3600.0 / 1e6)


MEMORY_PATH_RATE_HZ = 10.0   # path samples/s of the long memory dig (the simulator resamples to its state rate)


#: The bounded in-flight window of the second memory run (simulator inflight_window, samples).
MEMORY_INFLIGHT_WINDOW = 250


def memory(settings: RosSettings) -> dict[str, object]:
    """Simulator RSS growth over ``settings.memory_sim_s`` of sim time streamed as fast as possible: with the
    defaults, and again with ``inflight_window`` MEMORY_INFLIGHT_WINDOW (``*_inflight_window`` keys)."""
    figures: dict[str, object] = {}
    for suffix, params in (("", None), ("_inflight_window", {"inflight_window": MEMORY_INFLIGHT_WINDOW})):
        with tempfile.TemporaryDirectory(prefix="bench_memory_") as workdir:
            run = run_graph(Path(workdir), settings.memory_rate_hz, 0.0, settings.memory_sim_s, settings.deadline_s,
                            path_rate_hz=MEMORY_PATH_RATE_HZ, sample_rss=True, simulator_params=params)
        rss_mb = [sample[1] / 1e6 for sample in run.rss]
        figures.update({f"rss_growth_mb_per_sim_hour{suffix}": rss_growth_mb_per_sim_hour(run),
                        f"rss_start_mb{suffix}": rss_mb[0], f"rss_end_mb{suffix}": rss_mb[-1],
                        f"rss_max_mb{suffix}": max(rss_mb), f"rss_samples{suffix}": len(rss_mb),
                        f"rss_stream_wall_s{suffix}": run.stream_wall_s,
                        f"ros_rtf_memory_run{suffix}": run.sim_s / run.stream_wall_s})
        figures["rss_sim_s"] = run.sim_s
        figures["rss_extrapolated"] = run.sim_s < 3600.0
    figures["rss_inflight_window"] = MEMORY_INFLIGHT_WINDOW
    return figures