"""The benchmark harness works (issue 6): ``bench/run.py --smoke`` writes every figure as a finite number.

Asserts the harness, never the speed: no figure is compared with a goal here (no timed assertions).
The key list is the one issue 6 asks for, typed here from the issue rather than imported from the harness,
so a figure dropped from bench/run.py fails this test.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
RUN = REPO / "bench" / "run.py"
sys.path.insert(0, str(REPO))

from bench.harness import median_seconds, ratio  # noqa: E402
from bench.offline import scaling_exponent  # noqa: E402
from bench.ros_bench import jitter_ms  # noqa: E402

ISSUE_KEYS = (
    "offline_samples_per_s", "pinocchio_loop_samples_per_s", "mujoco_loop_samples_per_s",
    "offline_scaling_exponent", "ros_rtf_100hz", "ros_rtf_1khz", "pipeline_msgs_per_s",
    "bare_rclpy_msgs_per_s", "bag_messages_lost", "first_state_latency_s", "jitter_p99_ms_100hz",
    "jitter_p99_ms_1khz", "jitter_p50_ms_100hz", "jitter_p50_ms_1khz", "rss_growth_mb_per_sim_hour",
    "offline_over_mujoco", "offline_over_pinocchio_loop", "pipeline_over_bare_rclpy",
)
MACHINE_KEYS = ("cpu_model", "cpu_cores", "python", "packages")
SMOKE_DEADLINE_S = 900


def run_bench(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(RUN), *args], capture_output=True, text=True,
                          timeout=SMOKE_DEADLINE_S, cwd=REPO)


@pytest.mark.ros
@pytest.mark.slow
def test_smoke_run_writes_every_figure(tmp_path: Path) -> None:
    out = tmp_path / "results.json"
    proc = run_bench("--smoke", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(out.read_text())
    for key in ISSUE_KEYS:
        assert key in results, f"{key} missing"
        value = results[key]
        assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{key} = {value!r}"
        assert math.isfinite(value), f"{key} = {value!r}"
    for key in MACHINE_KEYS:
        assert results["machine"][key], f"machine.{key} empty"
    assert results["rss_extrapolated"] is True        # a smoke run is far shorter than a sim-hour
    assert "| figure |" in proc.stdout                 # the markdown table is printed
    # the ratios are the ratios of the figures printed beside them
    assert results["offline_over_mujoco"] == pytest.approx(
        results["offline_samples_per_s"] / results["mujoco_loop_samples_per_s"])
    assert results["pipeline_over_bare_rclpy"] == pytest.approx(
        results["pipeline_msgs_per_s"] / results["bare_rclpy_msgs_per_s"])


def test_bad_section_is_one_line_error(tmp_path: Path) -> None:
    proc = run_bench("--smoke", "--only", "offline,warp", "--out", str(tmp_path / "r.json"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "warp" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r.json").exists()


def test_quick_run_never_overwrites_full_results() -> None:
    full = REPO / "bench" / "results.json"
    before = full.stat().st_mtime_ns if full.exists() else None
    proc = run_bench("--quick", "--out", str(full))
    assert proc.returncode == 2 and "results.json" in proc.stderr
    assert (full.stat().st_mtime_ns if full.exists() else None) == before


def test_scaling_exponent_recovers_a_power_law() -> None:
    samples = np.logspace(3, 6, 7)
    for exponent in (0.5, 1.0, 1.3):
        assert scaling_exponent(samples, 2e-7 * samples ** exponent) == pytest.approx(exponent, rel=1e-9)


def test_jitter_of_known_periods() -> None:
    rate_hz = 1000.0
    deviations_s = np.array([0.0, 1e-4, -2e-4, 3e-4] * 25)          # 100 periods
    receipts = np.concatenate(([0.0], np.cumsum(1.0 / rate_hz + deviations_s)))
    p50, p99 = jitter_ms(list(receipts), rate_hz)
    assert p50 == pytest.approx(np.percentile(np.abs(deviations_s), 50) * 1e3)
    assert p99 == pytest.approx(np.percentile(np.abs(deviations_s), 99) * 1e3)


def test_median_and_ratio_helpers() -> None:
    calls = []
    seconds = median_seconds(lambda: calls.append(1), repeats=3, min_seconds=0.0)
    assert len(calls) == 4 and seconds >= 0.0                      # one warm-up + one call per repeat
    assert ratio(6.0, 3.0) == 2.0 and math.isnan(ratio(1.0, 0.0))
