"""``excavator dig`` through the real node graph (separate processes, own ROS domain via cli/graph.py).

A short dig is recorded; the bag must read back with rosbags (ROS 2 Kilted type store) with every topic
of the contract and the expected message counts; its summary must agree with the pure model run directly
(pipeline.run_dig of the same path sampled at the state rate); ``excavator report`` on the bag must
reproduce that summary exactly. Deadlines are for waiting only; nothing asserts how long a run took.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from excavator_ros.model import pipeline
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import CYLINDER_NAMES, load_config
from excavator_ros.model.trajectories import sample_count

pytestmark = [pytest.mark.ros, pytest.mark.xdist_group("dig_graph")]

TYPESTORE = get_typestore(Stores.ROS2_KILTED)
CFG = load_config()
ARM = Arm.from_config(CFG)
PROFILE = "deep"
DURATION_S = 2.0
STATE_RATE_HZ = 50.0
DEADLINE_S = 300.0
EXCAVATOR = str(Path(sys.executable).with_name("excavator"))
STATE_TOPICS = ("/clock", "/joint_states", "/cylinder_states", "/cylinder_power", "/bucket_tip", "/digging_force",
                "/bucket_load", "/pin_forces/a", "/pin_forces/b", "/pin_forces/c")
LATCHED_TOPICS = ("/robot_description", "/bucket_tip_path", "/cylinder_trajectory")
#: The graph resamples the 1000 Hz cylinder trajectory at the state rate, the direct run samples the path
#: at the state rate: both spline rules agree to ~1e-5 relative on forces, power and energy.
MODEL_RTOL = 1e-3


def _env() -> dict[str, str]:
    """The CLI leases its own ROS domain; this process's environment stays local-only as well."""
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def excavator(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXCAVATOR, *args], capture_output=True, text=True, timeout=DEADLINE_S, env=_env())


def assert_close(actual: object, expected: object, path: str = "summary") -> None:
    if isinstance(expected, dict):
        assert set(actual) == set(expected), path
        for key in expected:
            assert_close(actual[key], expected[key], f"{path}.{key}")
    elif isinstance(expected, float):
        assert actual == pytest.approx(expected, rel=MODEL_RTOL, abs=1e-9), path
    else:
        assert actual == expected, path


@pytest.fixture(scope="module")
def mixed_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dig") / "run"
    result = excavator("dig", "--profile", PROFILE, "--duration", str(DURATION_S), "--state-rate",
                       str(STATE_RATE_HZ), "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out


def test_bag_has_every_topic_with_the_expected_counts(mixed_run: Path) -> None:
    samples = sample_count(DURATION_S, STATE_RATE_HZ)
    with Reader(mixed_run / "bag") as reader:
        counts = {}
        for conn in reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
        for topic in STATE_TOPICS:
            assert counts.get(topic) == samples, (topic, counts.get(topic))
        for topic in LATCHED_TOPICS:
            assert counts.get(topic) == 1, (topic, counts.get(topic))
        statuses = [json.loads(TYPESTORE.deserialize_cdr(data, conn.msgtype).data)
                    for conn, _, data in reader.messages() if conn.topic == "/run_status"]
        cylinder_states = [TYPESTORE.deserialize_cdr(data, conn.msgtype)
                           for conn, _, data in reader.messages() if conn.topic == "/cylinder_states"]
    assert statuses[-1]["state"] == "complete"
    assert statuses[-1]["samples"] == samples
    assert list(cylinder_states[0].name) == list(CYLINDER_NAMES)
    assert cylinder_states[0].effort.dtype.kind == "f"


def test_summary_agrees_with_the_pure_model(mixed_run: Path) -> None:
    summary = json.loads((mixed_run / "report" / "summary.json").read_text())
    direct = pipeline.run_dig(ARM, PROFILE, DURATION_S, rate_hz=STATE_RATE_HZ).summary()
    assert summary["samples"] == direct["samples"]
    assert_close(summary, direct)


def test_excavator_report_reproduces_the_summary(mixed_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    result = excavator("report", str(mixed_run / "bag"), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert json.loads((out / "summary.json").read_text()) == json.loads((mixed_run / "report" / "summary.json").read_text())


def test_force_condition_reports_the_open_loop_drift(tmp_path: Path) -> None:
    out = tmp_path / "force"
    result = excavator("dig", "--profile", PROFILE, "--duration", str(DURATION_S), "--state-rate",
                       str(STATE_RATE_HZ), "--condition", "force", "--out", str(out))
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "report" / "summary.json").read_text())
    assert summary["condition"] == "force"
    direct = pipeline.run_dig(ARM, PROFILE, DURATION_S, condition="force")
    # the open-loop drift is tiny (forces from the exact inverse dynamics); both integrate the same RK4 rule
    assert summary["drift_m"] == pytest.approx(direct.drift_m, rel=0.05, abs=1e-6)
    assert summary["peak_power_W"]["total"] == pytest.approx(direct.summary()["peak_power_W"]["total"], rel=MODEL_RTOL)


# SIGINT of `excavator dig` and a node dying mid-dig: test/ros/test_faults.py.
