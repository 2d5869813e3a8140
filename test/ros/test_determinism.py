"""Determinism and isolation (issue 7).

* Determinism: two digs through the node graph with the same inputs record byte-identical message payloads
  (raw CDR of every message, per topic, in order) -- all stamps are sim time -- and the same bag time
  stamps for every stamped topic.
* Isolation: two ``excavator dig`` runs at once on one machine (different profiles) never see each other's
  topics: each bag holds exactly its own run -- one run, its own sample count, its own commanded path.

Processes come from the shared launcher (excavator_ros.cli.graph: run_dig / ProcessGraph lease distinct
ROS_DOMAIN_IDs) or the ``excavator`` console script. Deadlines only, no timed assertions.
"""
from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from excavator_ros.cli import graph
from excavator_ros.io import bags
from excavator_ros.io.bags import leads_with_time
from excavator_ros.model import trajectories
from excavator_ros.model.config import load_config

pytestmark = pytest.mark.ros

CFG = load_config()
STATE_RATE_HZ = 50.0
DURATION_S = 3.0
DEADLINE_S = 180.0
EXCAVATOR = str(Path(sys.executable).with_name("excavator"))


def raw_messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """(bag time stamp, raw CDR) of every message, per topic, in bag order."""
    out: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    with Reader(bag) as reader:
        for conn, stamp, data in reader.messages():
            out[conn.topic].append((stamp, bytes(data)))
    return dict(out)


def test_same_inputs_give_byte_identical_payloads(tmp_path: Path) -> None:
    runs = [graph.run_dig(tmp_path / f"bag{i}", tmp_path / f"logs{i}", profile="deep", duration_s=DURATION_S,
                          state_rate_hz=STATE_RATE_HZ, timeout_s=DEADLINE_S) for i in range(2)]
    first, second = (raw_messages(run.bag) for run in runs)
    assert first.keys() == second.keys()
    assert len(first["/joint_states"]) == runs[0].run_status["samples"] > 1
    types = bags.bag_info(runs[0].bag).types
    for topic in first:
        assert [data for _, data in first[topic]] == [data for _, data in second[topic]], topic
        if leads_with_time(types[topic]):
            assert [t for t, _ in first[topic]] == [t for t, _ in second[topic]], topic


def _commanded_xz(bag: Path) -> np.ndarray:
    path = bags.read_messages(bag, ["/bucket_tip_path"])["/bucket_tip_path"][-1][1]
    return np.array([[p.pose.position.x, p.pose.position.z] for p in path.poses], dtype=np.float64)


def test_two_concurrent_digs_never_see_each_other(tmp_path: Path) -> None:
    profiles = ("deep", "shallow")
    outs = {p: tmp_path / p for p in profiles}
    digs = {p: subprocess.Popen([EXCAVATOR, "dig", "--profile", p, "--duration", str(DURATION_S),
                                 "--state-rate", str(STATE_RATE_HZ), "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for p, out in outs.items()}
    outputs = {}
    for p, dig in digs.items():
        try:
            outputs[p] = dig.communicate(timeout=DEADLINE_S)
        except subprocess.TimeoutExpired:
            for other in digs.values():
                other.kill()
            pytest.fail(f"excavator dig --profile {p} did not finish within {DEADLINE_S} s")
    failed = {p: (dig.returncode, outputs[p][0][-1500:], outputs[p][1][-1500:])
              for p, dig in digs.items() if dig.returncode != 0}
    assert not failed, f"(exit code, stdout, stderr) of the failed digs (node logs in {tmp_path}/*/logs): {failed}"
    samples = trajectories.sample_count(DURATION_S, STATE_RATE_HZ)
    for p, out in outs.items():
        bag = out / "bag"
        info = bags.bag_info(bag)
        for topic in ("/joint_states", "/cylinder_states", "/bucket_tip", "/clock"):
            assert info.counts[topic] == samples, (p, topic, info.counts[topic])
        assert info.counts["/bucket_tip_path"] == 1
        assert info.custom_data["profile"] == p
        statuses = [json.loads(m.data) for _, m in bags.read_messages(bag, ["/run_status"])["/run_status"]]
        assert {s["run"] for s in statuses} <= {0, 1}
        expected = trajectories.paper_path(CFG, p, DURATION_S).xz
        np.testing.assert_allclose(_commanded_xz(bag), expected, rtol=0.0, atol=1e-9)
