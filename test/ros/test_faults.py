"""Faults (issue 7): nodes killed mid-run, Ctrl-C of ``excavator dig`` -- with nothing lost.

* SIGKILL of bag_recorder mid-run: after ``excavator bag-repair`` (io.bags.repair) the bag is readable and
  holds every state sample from the start up to at most 1 s of sim time (real_time_factor 1.0) before the
  kill -- the recorder writes its open chunk every ``flush_period_s``.
* SIGKILL of the simulator mid-run, then a new simulator: the latched ``cylinder_trajectory`` (ik_solver)
  reaches it and it completes a run.
* Ctrl-C (SIGINT to the job's process group) or SIGTERM of ``excavator dig``: exit status 130, every
  child process ends, the bag is closed (metadata.yaml written, readable without repair).
* A node that dies during ``excavator dig``: exit status 1, one ``excavator: error:`` line naming it,
  no hang (the CLI's deadlines; this test only bounds its own wait).

Processes are started by the shared launcher (excavator_ros.cli.graph.ProcessGraph: own ROS_DOMAIN_ID,
localhost discovery) or as the ``excavator`` console script. Deadlines only, no timed assertions.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from excavator_ros.cli.graph import Probe, ProcessGraph, stream_topics_resolved
from excavator_ros.io import bags
from excavator_ros.model import conditions, trajectories
from excavator_ros.model.config import CYLINDER_NAMES, load_config
from excavator_ros.model.arm import Arm
from excavator_ros.nodes.common import joint_trajectory_message, time_msg

pytestmark = pytest.mark.ros

CFG = load_config()
ARM = Arm.from_config(CFG)
STATE_RATE_HZ = 50.0
PATH_RATE_HZ = 50.0
#: Most sim time a SIGKILLed recorder may lose (issue 7).
MAX_LOSS_S = 1.0
DEADLINE_S = 90.0
EXCAVATOR = str(Path(sys.executable).with_name("excavator"))


def cylinder_trajectory(duration_s: float):
    """The ik_solver's answer to the standard profile, from the pure model."""
    motion = conditions.displacement(ARM, trajectories.paper_path(CFG, CFG.digging.standard_profile, duration_s,
                                                                  PATH_RATE_HZ))
    return joint_trajectory_message(CYLINDER_NAMES, motion.t - motion.t[0], time_msg(0.0), positions=motion.c,
                                    velocities=motion.cd, accelerations=motion.cdd)


def last_clock_s(clock: list) -> float:
    return clock[-1].clock.sec + clock[-1].clock.nanosec * 1e-9 if clock else -1.0


# --------------------------------------------------------------------------------------- recorder kill
def test_sigkilled_recorder_leaves_a_repairable_bag(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    duration = 8.0
    with ProcessGraph(tmp_path / "logs") as graph, Probe(graph.domain_id) as probe:
        recorder_status = probe.subscribe("recorder_status")
        clock = probe.subscribe("/clock")
        graph.start("bag_recorder", {"bag_path": str(bag), "use_sim_time": True})
        graph.wait_until(lambda: recorder_status, DEADLINE_S, "recorder_status")
        graph.start("simulator", {"state_rate_hz": STATE_RATE_HZ, "real_time_factor": 1.0})
        streams = stream_topics_resolved("/")
        graph.wait_until(lambda: all(probe.status("recorder_status")["matched"].get(t, 0) for t in streams),
                         DEADLINE_S, "the recorder to match every simulator stream")
        probe.publish("cylinder_trajectory", cylinder_trajectory(duration))
        graph.wait_until(lambda: last_clock_s(clock) >= duration / 2, DEADLINE_S, "half of the run")
        killed_at = last_clock_s(clock)
        graph.kill("bag_recorder")
    assert not (bag / "metadata.yaml").exists(), "the kill should leave the bag unfinished"
    code = subprocess.run([EXCAVATOR, "bag-repair", str(bag)], capture_output=True, text=True, timeout=120)
    assert code.returncode == 0, code.stderr
    joint_states = bags.joint_series(bags.read_messages(bag, ["/joint_states"])["/joint_states"])
    expected = np.arange(joint_states.t.size) / STATE_RATE_HZ
    np.testing.assert_allclose(joint_states.t, expected, rtol=0.0, atol=1e-9)   # from the start, no gap
    assert joint_states.t[-1] >= killed_at - MAX_LOSS_S, (joint_states.t[-1], killed_at)
    info = bags.bag_info(bag)
    assert info.counts["/clock"] >= joint_states.t.size


# -------------------------------------------------------------------------------------- simulator kill
def test_restarted_simulator_gets_the_latched_inputs_and_completes(tmp_path: Path) -> None:
    with ProcessGraph(tmp_path / "logs") as graph, Probe(graph.domain_id) as probe:
        run_status = probe.subscribe("run_status")
        sim = {"state_rate_hz": STATE_RATE_HZ, "real_time_factor": 1.0}
        graph.start("simulator", sim)
        graph.start("trajectory_generator", {"duration": 6.0, "sample_rate_hz": PATH_RATE_HZ})
        graph.start("ik_solver", {})
        graph.wait_until(lambda: run_status and probe.status("run_status")["state"] == "running", DEADLINE_S,
                         "the first simulator to run")
        graph.kill("simulator")
        run_status.clear()
        graph.start("simulator", sim, name="simulator_restarted")
        final = graph.wait_until(lambda: run_status and probe.status("run_status")["state"] == "complete"
                                 and probe.status("run_status"), DEADLINE_S, "the new simulator's run")
        assert final["run"] == 1 and final["sent"] == final["samples"] > 1
        graph.check_alive()


# --------------------------------------------------------------------------------- excavator dig faults
def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc: no extra dependency)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def start_dig(out: Path, *extra: str) -> subprocess.Popen:
    """``excavator dig`` in a process group of its own, as a shell starts a foreground job."""
    return subprocess.Popen([EXCAVATOR, "dig", "--duration", "6", "--state-rate", str(STATE_RATE_HZ),
                             "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0)


def wait_for(condition, what: str, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"excavator dig ended ({proc.returncode}) before {what}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no {what} within {DEADLINE_S} s")
        time.sleep(0.1)


def simulator_streaming(out: Path) -> bool:
    log = out / "logs" / "simulator.log"
    return log.exists() and "run 1:" in log.read_text(errors="replace")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupted_dig_ends_every_child_and_closes_the_bag(tmp_path: Path, signum: int) -> None:
    """Ctrl-C in a terminal (SIGINT to the foreground process group) or SIGTERM: the launcher alone gets
    it (the nodes have process groups of their own), stops the nodes in order, and the bag is closed."""
    out = tmp_path / "run"
    dig = start_dig(out)
    wait_for(lambda: simulator_streaming(out), "a streaming simulator", dig)
    children = descendants(dig.pid)
    assert children, "the graph's node processes"
    assert all(os.getpgid(pid) == pid for pid in children), "every node leads a process group of its own"
    os.killpg(dig.pid, signum)
    try:
        _, err = dig.communicate(timeout=DEADLINE_S)
    except subprocess.TimeoutExpired:
        dig.kill()
        pytest.fail(f"excavator dig did not end after {signal.Signals(signum).name}")
    assert dig.returncode == 130, err
    assert "Traceback" not in err, err
    still = [pid for pid in children if alive(pid)]
    for pid in still:
        os.kill(pid, signal.SIGKILL)
    assert not still, f"child processes left running: {still}"
    info = bags.bag_info(out / "bag")          # closed: readable without bag-repair
    assert info.counts.get("/joint_states", 0) > 0


def test_a_node_that_dies_makes_dig_fail_with_one_line(tmp_path: Path) -> None:
    out = tmp_path / "run"
    dig = start_dig(out)
    wait_for(lambda: simulator_streaming(out), "a streaming simulator", dig)
    simulators = [pid for pid in descendants(dig.pid)
                  if b"excavator_ros.nodes.simulator" in Path(f"/proc/{pid}/cmdline").read_bytes()]
    assert len(simulators) == 1
    os.kill(simulators[0], signal.SIGKILL)
    try:
        _, err = dig.communicate(timeout=DEADLINE_S)
    except subprocess.TimeoutExpired:
        dig.kill()
        pytest.fail("excavator dig hangs after its simulator died")
    lines = err.splitlines()
    assert dig.returncode == 1, err
    assert len(lines) == 1 and lines[0].startswith("excavator: error:") and "simulator" in lines[0], err
    assert "Traceback" not in err, err
    assert not [pid for pid in descendants(dig.pid) if alive(pid)]
