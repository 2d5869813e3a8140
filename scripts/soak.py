#!/usr/bin/env python3
"""Soak test of the simulator (issue 7): one hour of sim time, no memory growth, no drift in the stamps.

Too long for CI; run by hand and record the result in docs/reliability.md::

    .venv/bin/python scripts/soak.py --sim-hours 1.0 --out /tmp/soak.json

What it does: starts one ``simulator`` (real_time_factor 0.0: as fast as the subscribers take it) on its
own ROS domain with the shared launcher (excavator_ros.cli.graph.ProcessGraph), and feeds it the standard
dig (config digging.standard_profile / standard_duration_s, cylinder trajectory from the pure model) run
after run -- each new ``cylinder_trajectory`` starts a new run, sim time continuing -- until the requested
sim time is streamed. A probe subscribes ``/clock`` (every sample) and ``run_status``.

Checks (printed as JSON, written to ``--out``; exit code 1 if one fails):

* stamps: every ``/clock`` stamp lies on the grid ``i / state_rate_hz`` (i = sample index since the node
  started) -- ``max_stamp_error_ns`` is the largest deviation, allowed ``--max-stamp-error-ns``; no sample
  lost or repeated (``clock_messages`` equals the sum of the runs' samples);
* memory: the simulator's resident set (VmRSS of /proc/<pid>/status) after each run; ``rss_growth_mb`` is
  the growth from the end of the first 10 % of the runs to the last run, allowed ``--max-rss-growth-mb``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from excavator_ros.cli.graph import Probe, ProcessGraph
from excavator_ros.model import conditions, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import CYLINDER_NAMES, load_config
from excavator_ros.nodes.common import joint_trajectory_message, node_defaults, time_msg

RUN_DEADLINE_S = 600.0
WARMUP_FRACTION = 0.1


def rss_mb(pid: int) -> float:
    """Resident set size of ``pid`` in MB (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def standard_trajectory(arm: Arm):
    """The ik_solver's answer to the standard dig, from the pure model."""
    cfg = arm.cfg
    motion = conditions.displacement(arm, trajectories.paper_path(cfg, cfg.digging.standard_profile))
    return joint_trajectory_message(CYLINDER_NAMES, motion.t - motion.t[0], time_msg(0.0), positions=motion.c,
                                    velocities=motion.cd, accelerations=motion.cdd)


def stamp_errors_ns(clock: list, rate_hz: float) -> np.ndarray:
    """|stamp - i / rate| in ns of every /clock message i (vectorised)."""
    ns = np.array([m.clock.sec for m in clock], dtype=np.int64) * 1_000_000_000 + \
        np.array([m.clock.nanosec for m in clock], dtype=np.int64)
    grid = np.rint(np.arange(ns.size) * (1e9 / rate_hz)).astype(np.int64)
    return np.abs(ns - grid)


def soak(sim_hours: float, state_rate_hz: float, log_dir: Path) -> dict:
    arm = Arm.from_config(load_config())
    trajectory = standard_trajectory(arm)
    target_s = sim_hours * 3600.0
    runs, rss, started = [], [], time.monotonic()
    with ProcessGraph(log_dir) as graph, Probe(graph.domain_id) as probe:
        clock = probe.subscribe("/clock")
        probe.subscribe("run_status")
        node = graph.start("simulator", {"state_rate_hz": state_rate_hz, "real_time_factor": 0.0})
        graph.wait_until(lambda: probe.status("run_status") and probe.node.count_publishers("/clock"),
                         RUN_DEADLINE_S, "run_status and a matched /clock")
        while not runs or runs[-1]["sim_time"] < target_s:
            number = len(runs) + 1
            probe.publish("cylinder_trajectory", trajectory)
            status = graph.wait_until(
                lambda: (s := probe.status("run_status")) and s["run"] == number and s["state"] == "complete" and s,
                RUN_DEADLINE_S, f"run {number} to complete")
            graph.wait_until(lambda: len(clock) >= sum(r["samples"] for r in runs) + status["samples"],
                             RUN_DEADLINE_S, f"the /clock messages of run {number}")
            runs.append(status)
            rss.append(rss_mb(node.popen.pid))
            print(f"run {number}: sim time {status['sim_time']:.2f} s, simulator RSS {rss[-1]:.1f} MB",
                  file=sys.stderr, flush=True)
        errors = stamp_errors_ns(list(clock), state_rate_hz)
    warm = max(int(len(rss) * WARMUP_FRACTION), 1) - 1
    return {
        "sim_hours_requested": sim_hours,
        "sim_time_s": runs[-1]["sim_time"],
        "runs": len(runs),
        "state_rate_hz": state_rate_hz,
        "clock_messages": int(errors.size),
        "samples_published": int(sum(r["samples"] for r in runs)),
        "max_stamp_error_ns": int(errors.max()),
        "rss_mb_first_run": rss[0],
        "rss_mb_after_warmup": rss[warm],
        "rss_mb_last_run": rss[-1],
        "rss_growth_mb": rss[-1] - rss[warm],
        "wall_time_s": time.monotonic() - started,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim-hours", type=float, default=1.0, help="sim time to stream (h); default 1.0")
    parser.add_argument("--state-rate", type=float, default=node_defaults("simulator")["state_rate_hz"],
                        help="simulator state_rate_hz (default: config/nodes.yaml)")
    parser.add_argument("--max-stamp-error-ns", type=int, default=1, help="allowed stamp deviation (ns)")
    parser.add_argument("--max-rss-growth-mb", type=float, default=5.0, help="allowed RSS growth (MB)")
    parser.add_argument("--out", type=Path, default=None, help="JSON result file to write (must not exist)")
    args = parser.parse_args(argv)
    if args.out is not None and args.out.exists():
        print(f"soak: error: --out {args.out}: already exists; refusing to overwrite it", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="soak_logs_") as logs:
        result = soak(args.sim_hours, args.state_rate, Path(logs))
    result["passed"] = bool(result["max_stamp_error_ns"] <= args.max_stamp_error_ns
                            and result["clock_messages"] == result["samples_published"]
                            and result["rss_growth_mb"] <= args.max_rss_growth_mb)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
