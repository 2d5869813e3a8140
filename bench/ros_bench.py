"""ROS benchmarks (issue 6): the node graph at full speed and in real time, each beside bare rclpy.

Throughput (real_time_factor 0, states at 100 Hz and 1 kHz, the standard dig)
    The graph of excavator_ros.cli.graph (simulator, trajectory_generator, ik_solver, bag_recorder, each
    its own process on an isolated ROS domain) plus bench/probe.py. From the probe's wall-clock receipt
    times: RTF = sim duration / (run_status complete - first joint_states), messages/s into the bag =
    messages of the simulator streams in the bag / the same wall time, first-state latency = first
    joint_states - launch of the graph. bag_messages_lost = published (run_status counts) - in the bag.
    Peer: bench/ros_peer.py, one publisher process and one raw EventsExecutor subscriber process, the same
    topics, types and number of messages, reliable keep_all (the middleware ceiling).

Real time (real_time_factor 1.0)
    The probe records ``time.monotonic()`` at the receipt of every joint_states message; the jitter of a
    period is |t[i+1] - t[i] - 1/rate|, reported as p50 and p99 in ms (all periods of the run). Peer:
    bench/ros_peer.py paced by absolute wall-clock deadlines, measured by the same computation.

Memory
    The simulator's RSS (psutil) sampled while it streams a long dig as fast as it can; growth per
    sim-hour = least-squares slope of RSS against sim time (sim time of a sample = the probe's count of
    states / state rate). The full run streams one hour of sim time; --quick streams less and extrapolates
    (``rss_extrapolated`` and ``rss_sim_s`` in the JSON say so).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.harness import ratio

REPO_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class RosSettings:
    repeats: int
    dig_duration_s: float          # throughput and jitter runs
    rates_hz: tuple[float, ...]
    memory_sim_s: float            # sim time streamed for the RSS figure
    memory_rate_hz: float
    deadline_s: float


FULL = RosSettings(repeats=3, dig_duration_s=7.5, rates_hz=(100.0, 1000.0), memory_sim_s=3600.0,
                   memory_rate_hz=100.0, deadline_s=900.0)
QUICK = RosSettings(repeats=1, dig_duration_s=2.0, rates_hz=(100.0, 1000.0), memory_sim_s=60.0,
                    memory_rate_hz=100.0, deadline_s=120.0)
SMOKE = RosSettings(repeats=1, dig_duration_s=1.0, rates_hz=(100.0, 1000.0), memory_sim_s=10.0,
                    memory_rate_hz=100.0, deadline_s=120.0)


def jitter_ms(receipt_monotonic_s: list[float], rate_hz: float) -> tuple[float, float]:
    """(p50, p99) of |period - 1/rate| in ms over consecutive receipt times."""
    periods = np.diff(np.asarray(receipt_monotonic_s, dtype=float))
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
             deadline_s: float) -> dict[str, object]:
    """One bare rclpy publisher -> subscriber run; the figures it gives."""
    sub_json, pub_json = workdir / "peer_sub.json", workdir / "peer_pub.json"
    common = ["--samples", str(samples), "--rate-hz", repr(rate_hz), "--deadline-s", repr(deadline_s)]
    launched = time.time()
    subscriber = bench_process("ros_peer", ["subscribe", *common, "--out", str(sub_json)], env,
                               workdir / "peer_sub.log")
    publisher = bench_process("ros_peer", ["publish", *common, *(["--paced"] if paced else []),
                                           "--out", str(pub_json)], env, workdir / "peer_pub.log")
    wait_all([publisher, subscriber], deadline_s)
    sub, pub = json.loads(sub_json.read_text()), json.loads(pub_json.read_text())
    received = sum(sub["received"].values())
    wall_s = sub["last_wall_s"] - pub["start_wall_s"]
    p50, p99 = jitter_ms(sub["state_monotonic_s"], rate_hz)
    return {"msgs_per_s": received / wall_s, "rtf": (samples - 1) / rate_hz / wall_s,
            "lost": pub["published"] - received, "first_message_latency_s": sub["first_wall_s"] - launched,
            "jitter_p50_ms": p50, "jitter_p99_ms": p99}
