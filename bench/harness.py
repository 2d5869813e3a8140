"""Shared pieces of the benchmark harness (issue 6): repeated timing with medians, ratios, machine info.

Every figure of bench/run.py is the median over repeated runs and is reported beside a peer measured in
the same run, so machine load (2 shared cores) hits both alike; the ratio is the number to read.
"""
from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from importlib import metadata

PACKAGES = ("excavator_ros", "numpy", "scipy", "pin", "mujoco", "rosbags", "ros-kilted-rclpy",
            "ros-rmw-fastrtps-cpp", "ros-fastdds", "psutil")


def seconds_per_call(fn: Callable[[], object], min_seconds: float) -> float:
    """Wall seconds per call of ``fn``: calls it until ``min_seconds`` have passed (at least once)."""
    calls = 0
    start = time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return elapsed / calls


def median_seconds(fn: Callable[[], object], repeats: int, min_seconds: float = 0.02) -> float:
    """Median over ``repeats`` of :func:`seconds_per_call` (one warm-up call first, not counted)."""
    fn()
    return statistics.median(seconds_per_call(fn, min_seconds) for _ in range(repeats))


def ratio(numerator: float, denominator: float) -> float:
    """numerator / denominator, NaN when the denominator is 0 or NaN (never raises)."""
    if not denominator or denominator != denominator:
        return float("nan")
    return numerator / denominator


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (Linux), else platform.processor()."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def package_versions() -> dict[str, str]:
    """Installed versions of the packages the figures depend on ("missing" if not installed)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    return versions


def machine_info() -> dict[str, object]:
    """Where the figures were measured: CPU, cores, load, OS, Python, package versions, RMW."""
    return {
        "cpu_model": cpu_model(),
        "cpu_cores": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "rmw_implementation": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
        "packages": package_versions(),
    }
