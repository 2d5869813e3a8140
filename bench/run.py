"""excavator_ros benchmarks (issue 6): every figure beside a peer measured in the same run.

    python bench/run.py                 # everything (writes bench/results.json)
    python bench/run.py --quick         # smoke run of about a minute (bench/results_quick.json)
    python bench/run.py --smoke         # the smallest run, for the test suite (bench/results_smoke.json)
    python bench/run.py --quick --out FILE --only offline,ros

Sections (bench/README.md and docs/benchmarks.md describe the method):
    offline   the mixed-condition dig (model.pipeline.run_dig) vs Pinocchio rnea / MuJoCo mj_inverse loops,
              and the scaling exponent over 1e3..1e6 samples (bench/offline.py);
    ros       the node graph at real_time_factor 0 (RTF, messages/s into the bag, lost messages, first-state
              latency) vs bare rclpy across two processes (bench/ros_bench.py, bench/ros_peer.py);
    realtime  joint_states period jitter at real_time_factor 1 vs a paced bare rclpy publisher;
    memory    simulator RSS growth per sim-hour.
Each figure is the median over the mode's repeats. The JSON has flat keys (the figures and ratios),
``machine`` (where it ran), ``mode`` and ``settings``. A markdown table is printed at the end.
Bad arguments: one line ``run.py: error: ...`` and exit status 2; a benchmark that fails (a node died, a
deadline passed): one line and exit status 1, no JSON written.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

if __package__ in (None, ""):        # `python bench/run.py`: make `bench` and the repo importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.harness import machine_info                    # noqa: E402

BENCH_DIR = Path(__file__).resolve().parent
FULL_RESULTS = BENCH_DIR / "results.json"
DEFAULT_OUT = {"full": FULL_RESULTS, "quick": BENCH_DIR / "results_quick.json",
               "smoke": BENCH_DIR / "results_smoke.json"}
SECTIONS = ("offline", "ros", "realtime", "memory")


class UsageError(Exception):
    """A bad command line: printed as one line, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise UsageError(message)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = OneLineParser(prog="run.py", description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="smoke run of about a minute")
    mode.add_argument("--smoke", action="store_true", help="the smallest run (test suite)")
    parser.add_argument("--out", type=Path, help="JSON path (default: bench/results[_quick|_smoke].json)")
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help=f"comma-separated sections to run, of {','.join(SECTIONS)} (default: all)")
    args = parser.parse_args(argv)
    args.mode = "quick" if args.quick else "smoke" if args.smoke else "full"
    args.sections = tuple(s.strip() for s in args.only.split(",") if s.strip())
    unknown = [s for s in args.sections if s not in SECTIONS]
    if unknown or not args.sections:
        raise UsageError(f"--only {args.only!r}: unknown section {unknown[0] if unknown else '(none)'}; "
                         f"choose from {','.join(SECTIONS)}")
    args.out = args.out or DEFAULT_OUT[args.mode]
    if args.mode != "full" and args.out.resolve() == FULL_RESULTS:
        raise UsageError(f"--out {args.out}: a --{args.mode} run never overwrites the full results")
    if not args.out.parent.is_dir():
        raise UsageError(f"--out {args.out}: folder {args.out.parent} does not exist")
    return args


def mode_settings(mode: str) -> dict[str, object]:
    """The offline and ROS settings of a mode (imported here, after the command line was checked)."""
    from bench import offline, ros_bench
    return {"offline": getattr(offline, mode.upper()), "ros": getattr(ros_bench, mode.upper())}


def run_sections(settings: dict[str, object], sections: tuple[str, ...]) -> dict[str, object]:
    """The figures of the chosen sections (flat dict)."""
    from bench import offline, ros_bench
    from excavator_ros.model.arm import Arm
    from excavator_ros.model.config import load_config

    figures: dict[str, object] = {}
    ros_settings = settings["ros"]
    if "offline" in sections:
        figures.update(offline.run(Arm.from_config(load_config()), settings["offline"]))
    if "ros" in sections:
        figures.update(ros_bench.throughput(ros_settings))
    if "realtime" in sections:
        figures.update(ros_bench.realtime(ros_settings))
    if "memory" in sections:
        figures.update(ros_bench.memory(ros_settings))
    return figures


RATES = (("100hz", "100 Hz"), ("1khz", "1 kHz"))      # JSON key suffix, label
RTF_GOALS = {"100hz": ">= 50", "1khz": ">= 5"}
JITTER_GOALS = {"p50": "", "p99": "<= 1 ms"}


def _rtf_row(tag: str, label: str) -> tuple:
    return (f"ROS RTF, {label} states", f"ros_rtf_{tag}", "bare rclpy", f"bare_rclpy_rtf_{tag}",
            f"ros_rtf_over_bare_rclpy_{tag}", RTF_GOALS[tag])


def _jitter_row(quantile: str, tag: str, label: str) -> tuple:
    return (f"jitter {quantile}, ms, {label}", f"jitter_{quantile}_ms_{tag}", "paced bare rclpy",
            f"bare_rclpy_jitter_{quantile}_ms_{tag}", f"jitter_{quantile}_over_bare_rclpy_{tag}",
            JITTER_GOALS[quantile])


ROWS = (
    # (label, ours, peer label, peer, ratio key, goal)
    ("offline mixed dig, samples/s", "offline_samples_per_s", "MuJoCo mj_inverse loop",
     "mujoco_loop_samples_per_s", "offline_over_mujoco", ">= 1e6 and >= 5x MuJoCo"),
    ("offline mixed dig, samples/s", "offline_samples_per_s", "Pinocchio rnea loop",
     "pinocchio_loop_samples_per_s", "offline_over_pinocchio_loop", ""),
    ("same, glibc's default heap (no keep_heap)", "offline_samples_per_s_glibc_default_heap",
     "MuJoCo mj_inverse loop", "mujoco_loop_samples_per_s", "offline_glibc_default_heap_over_mujoco", ""),
    ("offline scaling exponent (1e3..1e6 samples)", "offline_scaling_exponent", "", None, None, "~1"),
    *(_rtf_row(tag, label) for tag, label in RATES),
    ("messages/s into the bag (1 kHz)", "pipeline_msgs_per_s", "bare rclpy", "bare_rclpy_msgs_per_s",
     "pipeline_over_bare_rclpy", ">= 50% of bare"),
    ("bag messages lost (all runs)", "bag_messages_lost", "bare rclpy", "bare_rclpy_messages_lost", None, "0"),
    ("start -> first state, s", "first_state_latency_s", "bare rclpy start -> first message",
     "bare_rclpy_first_message_latency_s", "first_state_latency_over_bare_rclpy", ""),
    *(_jitter_row(quantile, tag, label) for tag, label in RATES for quantile in JITTER_GOALS),
    ("simulator RSS growth, MB per sim-hour", "rss_growth_mb_per_sim_hour", "", None, None, "<= 5 MB"),
    ("same, inflight_window 250", "rss_growth_mb_per_sim_hour_inflight_window", "", None, None, "<= 5 MB"),
    ("ROS RTF, 1 kHz, /clock on every sample", "ros_rtf_1khz_clock_every_sample", "", None, None, ""),
    ("messages/s into the bag (1 kHz)", "pipeline_msgs_per_s", "bare rclpy, message objects",
     "bare_rclpy_objects_msgs_per_s_1khz", None, ""),
    ("recorder lag behind run_status complete, s, 1 kHz", "recorder_lag_s_1khz", "", None, None, ""),
    *((f"simulator's own lateness p99, ms, {label} (its max beside it)", f"simulator_lateness_p99_ms_{tag}",
       "max", f"simulator_lateness_max_ms_{tag}", None, "") for tag, label in RATES),
)


def number(value: object) -> str:
    """A figure for the table: 3 significant digits, '-' when missing."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "-"
    if isinstance(value, int) or float(value).is_integer() and abs(value) < 1e6:
        return str(int(value))
    return f"{value:.3g}"


def markdown_table(results: dict[str, object]) -> str:
    """The figures as a markdown table: ours, the peer, the ratio and the goal."""
    lines = ["| figure | ours | peer | peer value | ours / peer | goal |", "|---|---|---|---|---|---|"]
    for label, key, peer_label, peer_key, ratio_key, goal in ROWS:
        if key not in results:
            continue
        peer = number(results.get(peer_key)) if peer_key else ""
        rat = number(results.get(ratio_key)) if ratio_key else ""
        lines.append(f"| {label} | {number(results[key])} | {peer_label} | {peer} | {rat} | {goal} |")
    machine = results["machine"]
    lines.append("")
    lines.append(f"{results['mode']} run, {machine['cpu_model']}, {machine['cpu_cores']} cores, "
                 f"load {machine['load_average_1min']:.2f}, Python {machine['python']}, "
                 f"{machine['rmw_implementation']}")
    return "\n".join(lines)


def write_json(path: Path, results: dict[str, object]) -> None:
    """Write atomically (a finished file or none), NaN/inf as null so the JSON stays standard."""
    def clean(value: object) -> object:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(clean(results), indent=2, sort_keys=True) + "\n")
    os.replace(partial, path)


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
    except UsageError as exc:
        print(f"run.py: error: {exc}", file=sys.stderr)
        return 2
    started = time.time()
    settings = mode_settings(args.mode)
    results: dict[str, object] = {"mode": args.mode, "sections": list(args.sections),
                                  "machine": machine_info(),
                                  "settings": {name: asdict(value) for name, value in settings.items()}}
    try:
        results.update(run_sections(settings, args.sections))
    except (RuntimeError, ValueError, OSError) as exc:     # GraphError is a RuntimeError
        print(f"run.py: error: benchmark failed: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    results["wall_s"] = time.time() - started
    write_json(args.out, results)
    print(markdown_table(results))
    print(f"\nwritten: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
