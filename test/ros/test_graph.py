"""The node graph as separate processes: a short default dig into a bag (plain and namespaced), late joiners
of the latched topics, and a recorder killed with SIGKILL whose bag is repaired."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg
from conftest import DEADLINE_S, wait_for

from excavator_ros.cli.graph import GraphError, run_dig, stream_topics_resolved
from excavator_ros.io import bags, topics
from excavator_ros.model import conditions, kinematics, trajectories
from excavator_ros.nodes import common
from excavator_ros.nodes.common import SIMULATOR_STREAMS

pytestmark = pytest.mark.ros
DURATION_S = 2.0
STATE_RATE_HZ = 100.0


@pytest.mark.parametrize("namespace, real_time_factor, state_rate_hz", [("", 0.0, 1000.0), ("/ex1", 1.0, 100.0)])
def test_dig_through_the_graph_records_every_published_message(tmp_path, arm, namespace, real_time_factor,
                                                               state_rate_hz):
    """As fast as possible at 1 kHz (the recorder drains batches from its readers) and in real time."""
    metadata = {"profile": "medium", "duration": DURATION_S, "condition": "mixed"}
    run = run_dig(tmp_path / "bag", tmp_path / "logs", profile="medium", duration_s=DURATION_S,
                  state_rate_hz=state_rate_hz, real_time_factor=real_time_factor, metadata=metadata,
                  namespace=namespace, timeout_s=DEADLINE_S)
    assert run.run_status["state"] == "complete"
    assert set(run.exit_codes.values()) == {0}
    if real_time_factor > 0.0:         # the simulator's own lateness behind its deadlines (no bound asserted)
        late = run.run_status["lateness_ms"]
        assert 0.0 <= late["p50"] <= late["p99"] <= late["max"]
    else:
        assert "lateness_ms" not in run.run_status
    info = bags.bag_info(run.bag)
    resolved = dict(zip(SIMULATOR_STREAMS, stream_topics_resolved(namespace or "/")))
    samples = trajectories.sample_count(DURATION_S, state_rate_hz)
    grid = np.linspace(0.0, DURATION_S, samples)
    sent = {topic: grid for topic in resolved}
    sent["/clock"] = grid[topics.clock_samples(grid, common.node_defaults("simulator")["clock_rate_hz"])]
    for topic, count in run.run_status["published"].items():
        assert count == sent[topic].size and info.counts[resolved[topic]] == count, topic    # nothing lost
    assert {k: json.loads(v) if k == "duration" else v for k, v in info.custom_data.items()} == metadata
    prefix = namespace.rstrip("/")
    messages = bags.read_messages(run.bag, [*resolved.values(), f"{prefix}/bucket_tip_path", "/clock"])
    for topic, name in resolved.items():     # every stream: each sample once, in order, at its sim time
        np.testing.assert_allclose([ts for ts, _ in messages[name]], np.round(sent[topic] * 1e9), atol=1.0,
                                   err_msg=name)
    commanded = trajectories.paper_path(arm.cfg, "medium", DURATION_S)
    (_, path_msg), = messages[f"{prefix}/bucket_tip_path"]
    np.testing.assert_allclose([[p.pose.position.x, p.pose.position.z] for p in path_msg.poses], commanded.xz,
                               atol=1e-12)
    joints = bags.joint_series(messages[f"{prefix}/joint_states"])
    assert joints.names == arm.joint_names
    # the bag is in sim time: clock and joint stamps are the state grid, bag time = header stamp
    np.testing.assert_allclose(joints.t, np.linspace(0.0, DURATION_S, samples), atol=1e-9)
    bag_time = np.array([ts for ts, _ in messages[f"{prefix}/joint_states"]]) * 1e-9
    np.testing.assert_allclose(bag_time, joints.t, atol=1e-9)
    # physics invariant: forward kinematics of the recorded joints follows the commanded path
    on_path = trajectories.spline(commanded.t, commanded.xz)(joints.t)
    np.testing.assert_allclose(kinematics.tip_position(arm, joints.position), on_path, atol=1e-4)


def test_late_joiners_get_the_latched_path_trajectory_and_description(graph, probe_factory, arm):
    first = probe_factory("first_probe")
    first.subscribe("run_status")
    graph.start("simulator", {"real_time_factor": 0.0})
    graph.start("ik_solver")
    graph.start("trajectory_generator", {"duration": DURATION_S, "sample_rate_hz": STATE_RATE_HZ})
    wait_for(graph, lambda: (s := first.status("run_status")) and s["state"] == "complete", "run complete")
    late = probe_factory("late_probe")
    got = {topic: late.subscribe(topic) for topic in ("bucket_tip_path", "cylinder_trajectory", "robot_description")}
    wait_for(graph, lambda: all(got.values()), "every latched topic")
    assert got["robot_description"][0].data == arm.urdf_text
    path = common.path_to_tip_path("bucket_tip_path", got["bucket_tip_path"][0])
    trajectory = common.trajectory_arrays("cylinder_trajectory", got["cylinder_trajectory"][0],
                                          arm.cylinder_names, ("positions",))
    np.testing.assert_allclose(trajectory["positions"], conditions.displacement(arm, path).c, rtol=1e-12)
    assert set(graph.stop().values()) == {0}


def test_recorder_killed_with_sigkill_leaves_a_repairable_bag(graph, probe, tmp_path, arm):
    bag = tmp_path / "bag"
    graph.start("bag_recorder", {"bag_path": str(bag), "metadata_json": json.dumps({"profile": "medium"})})
    graph.start("simulator", {"state_rate_hz": STATE_RATE_HZ, "real_time_factor": 1.0, "wait_for_subscribers": 1})
    probe.subscribe("recorder_status")
    streams = stream_topics_resolved("/")
    wait_for(graph, lambda: (s := probe.status("recorder_status")) and all(s["matched"].get(t) for t in streams),
             "recorder matched")
    motion = conditions.displacement(arm, trajectories.paper_path(arm.cfg, "medium", 4.0, STATE_RATE_HZ))
    probe.publish("cylinder_trajectory", common.joint_trajectory_message(
        arm.cylinder_names, motion.t, TimeMsg(), positions=motion.c, velocities=motion.cd, accelerations=motion.cdd))
    status = wait_for(graph, lambda: (s := probe.status("recorder_status"))["counts"]["/joint_states"] >= 150 and s,
                      "1.5 s of recording")
    graph.kill("bag_recorder")
    written = status["counts"]["/joint_states"]          # at least this many were written before the kill
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(bags.BagError, match="bag-repair"):
        bags.bag_info(bag)
    assert "repaired" in bags.repair(bag)
    info = bags.bag_info(bag)
    kept = info.counts["/joint_states"]
    assert written - STATE_RATE_HZ * 1.0 <= kept <= motion.t.size           # at most the last second lost
    assert info.custom_data == {"profile": "medium"}
    joints = bags.joint_series(bags.read_messages(bag, ["/joint_states"])["/joint_states"])
    np.testing.assert_allclose(joints.t, motion.t[:kept], atol=1e-9)      # a gap-free prefix of the run
    before = {p.name: p.read_bytes() for p in bag.iterdir()}

    second = graph.start("bag_recorder", {"bag_path": str(bag)}, name="second_recorder")
    assert second.popen.wait(timeout=DEADLINE_S) == 1
    log = second.log_path.read_text()
    assert "already exists; refusing to overwrite it" in log and "Traceback" not in log
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before           # nothing overwritten
    codes = graph.stop()
    assert codes == {"bag_recorder": -9, "simulator": 0, "second_recorder": 1}


def test_run_dig_refuses_an_existing_bag(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(GraphError, match="already exists"):
        run_dig(tmp_path / "bag", tmp_path / "logs")


SIGINT_RECORDER = """
import signal, sys, time
path = sys.argv[1]
def on_sigint(*_):
    signalled = time.monotonic()
    time.sleep(0.2)                           # a node's teardown
    with open(path, "w") as out:
        out.write(f"{signalled!r} {time.monotonic()!r}")
    sys.exit(0)
signal.signal(signal.SIGINT, on_sigint)
open(path + ".ready", "w").close()
while True:
    time.sleep(0.01)
"""


def test_stop_stops_one_node_at_a_time_last_started_first(tmp_path):
    """Nodes are stopped in sequence (Fast DDS can deadlock when participants are torn down while they
    handle each other's removal): each SIGINT comes only after the node stopped before it has ended."""
    from excavator_ros.cli.graph import NodeProcess, ProcessGraph
    with ProcessGraph(tmp_path / "logs") as graph:
        for name in ("first", "second", "third"):
            record = tmp_path / name
            popen = subprocess.Popen([sys.executable, "-c", SIGINT_RECORDER, str(record)])
            graph.nodes[name] = NodeProcess(name, "fake", popen, tmp_path / f"{name}.log")
            wait_for(graph, lambda: record.with_name(name + ".ready").exists(), f"{name} ready")
        codes = graph.stop()
    assert codes == {"first": 0, "second": 0, "third": 0}
    signalled, ended = {}, {}
    for name in codes:
        signalled[name], ended[name] = map(float, (tmp_path / name).read_text().split())
    assert signalled["third"] < signalled["second"] < signalled["first"]            # last started first
    assert ended["third"] < signalled["second"] and ended["second"] < signalled["first"]   # one at a time
