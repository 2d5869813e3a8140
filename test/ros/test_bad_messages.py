"""Bad messages (issue 7) at the nodes' inputs: ik_solver's ``bucket_tip_path`` and the simulator's
``cylinder_trajectory`` (mixed condition) and ``force_command`` (force condition).

Each case is one row of the catalogue in docs/reliability.md. One node process per input (module-scoped,
on its own leased ROS_DOMAIN_ID via excavator_ros.cli.graph.ProcessGraph, pinned to one xdist worker) gets
the cases one after the other; for each case:

* the node logs ONE error line naming the field (``poses[3].pose.position``, ``points[2].positions`` ...),
* the message is rejected: nothing is published for it (ik_solver: the latched ``cylinder_trajectory`` a
  late-joining transient_local subscription receives is still the last valid one; simulator: no run starts,
  ``run_status.run`` is unchanged and ``rejected`` counts it),
* the node keeps running: a good message right after it is answered (a new trajectory equal to the pure
  model's, or a completed run).

Good messages are built from the pure model (paper path -> conditions.displacement) with the nodes' own
message builders; the bad ones are single, named mutations of them. Deadlines only, no timed assertions.
"""
from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from excavator_ros.cli.graph import GraphError, Probe, ProcessGraph
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from excavator_ros.model import conditions, cylinders, dynamics, kinematics, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import CYLINDER_NAMES, load_config
from excavator_ros.nodes.common import duration_msg, joint_trajectory_message, path_message, time_msg

pytestmark = pytest.mark.ros

CFG = load_config()
ARM = Arm.from_config(CFG)
#: Path samples per second and simulator state rate of these tests: small messages, short runs.
PATH_RATE_HZ = 20.0
STATE_RATE_HZ = 20.0
DURATION_S = 1.5
DEADLINE_S = 60.0
#: Length of the run paced by the wall clock (real_time_factor 1.0) that a bad trajectory interrupts.
RUN_IN_WALL_TIME_S = 6.0


# ---------------------------------------------------------------------------------------- good inputs
def good_path(profile: str, duration_s: float = DURATION_S) -> trajectories.TipPath:
    return trajectories.paper_path(CFG, profile, duration_s, PATH_RATE_HZ)


def path_msg(tip_path: trajectories.TipPath):
    return path_message(tip_path, time_msg(0.0))


def motion_of(tip_path: trajectories.TipPath) -> conditions.JointMotion:
    return conditions.displacement(ARM, tip_path)


def cylinder_trajectory_msg(profile: str, duration_s: float = DURATION_S):
    motion = motion_of(good_path(profile, duration_s))
    return joint_trajectory_message(CYLINDER_NAMES, motion.t - motion.t[0], time_msg(0.0), positions=motion.c,
                                    velocities=motion.cd, accelerations=motion.cdd)


def force_command_msg(profile: str):
    """Constant cylinder forces that hold the first pose of the path against gravity (statics), with the
    path's first cylinder lengths and rates on point 0 (the force condition's initial state)."""
    motion = motion_of(good_path(profile))
    hold = dynamics.inverse_dynamics(ARM, motion.q[:1], np.zeros((1, 3)), np.zeros((1, 3))).cylinder_force[0]
    msg = JointTrajectory()
    msg.joint_names = list(CYLINDER_NAMES)
    for i, t in enumerate((0.0, DURATION_S)):
        point = JointTrajectoryPoint()
        point.time_from_start = duration_msg(t)
        point.effort = hold.tolist()
        if i == 0:
            point.positions, point.velocities = motion.c[0].tolist(), [0.0, 0.0, 0.0]
        msg.points.append(point)
    return msg


# ------------------------------------------------------------------------------------- the mutations
def _pose(msg, i: int):
    return msg.poses[i].pose


def _set(setter: Callable) -> Callable:
    """A mutation: deep copy of the good message, ``setter`` applied to the copy."""
    def mutate(msg):
        bad = copy.deepcopy(msg)
        setter(bad)
        return bad
    return mutate


def _tip_target(msg, i: int, xz: np.ndarray, phi: float | None = None) -> None:
    pose = _pose(msg, i)
    pose.position.x, pose.position.z = float(xz[0]), float(xz[1])
    if phi is not None:
        pose.orientation.y, pose.orientation.w = -math.sin(phi / 2.0), math.cos(phi / 2.0)


def _too_far(msg) -> None:
    _tip_target(msg, 4, np.asarray(ARM.boom_foot) + 2.0 * ARM.lengths.sum())


def _too_close(msg) -> None:
    phi = float(0.5 * (ARM.joint_lower + ARM.joint_upper).sum())
    _tip_target(msg, 4, np.asarray(ARM.boom_foot) + ARM.lengths[2] * kinematics.unit(phi), phi)


def _q_target(msg, i: int, q: np.ndarray) -> None:
    _tip_target(msg, i, kinematics.tip_position(ARM, q), float(q.sum()))


def _beyond_joint_limit(msg) -> None:
    q = 0.5 * (ARM.joint_lower + ARM.joint_upper)
    q[0] = ARM.joint_upper[0] + 0.05
    _q_target(msg, 4, q)


def _beyond_stroke(msg) -> None:
    q = 0.5 * (ARM.joint_lower + ARM.joint_upper)
    q[0] = ARM.joint_lower[0] + 0.02          # inside the joint limit, outside the boom cylinder's stroke
    assert cylinders.lengths(ARM, q)[0] < cylinders.stroke_limits(ARM)[0][0]
    _q_target(msg, 4, q)


def _stamp(msg, i: int, source: int) -> None:
    msg.poses[i].header.stamp = copy.deepcopy(msg.poses[source].header.stamp)


PATH_CASES = {
    # case: (mutation of a good bucket_tip_path, text the logged error must contain)
    "empty path": (_set(lambda m: setattr(m, "poses", [])), "no points"),
    "single pose": (_set(lambda m: setattr(m, "poses", m.poses[:1])), "single point"),
    "NaN position": (_set(lambda m: setattr(_pose(m, 3).position, "x", math.nan)), "poses[3].pose.position"),
    "inf position": (_set(lambda m: setattr(_pose(m, 3).position, "z", math.inf)), "poses[3].pose.position"),
    "NaN orientation": (_set(lambda m: setattr(_pose(m, 2).orientation, "w", math.nan)),
                        "poses[2].orientation"),
    "non-unit quaternion": (_set(lambda m: setattr(_pose(m, 2).orientation, "w", 2.0)), "unit quaternion"),
    "off the arm plane": (_set(lambda m: setattr(_pose(m, 1).position, "y", 0.5)), "poses[1].pose.position"),
    "repeated stamp": (_set(lambda m: _stamp(m, 5, 4)), "t[5]"),
    "decreasing stamp": (_set(lambda m: _stamp(m, 5, 2)), "t[5]"),
    "wrong frame": (_set(lambda m: setattr(m.header, "frame_id", "map")), "header.frame_id"),
    "target too far": (_set(_too_far), "too far"),
    "target too close": (_set(_too_close), "too close"),
    "beyond a joint limit": (_set(_beyond_joint_limit), "joint limit"),
    "beyond a stroke": (_set(_beyond_stroke), "stroke"),
}


def _point(msg, i: int):
    return msg.points[i]


TRAJECTORY_CASES = {
    "duplicated joint name": (_set(lambda m: setattr(m, "joint_names", [CYLINDER_NAMES[0]] * 2 + [CYLINDER_NAMES[2]])),
                              "joint_names[1]"),
    "wrong joint name": (_set(lambda m: setattr(m, "joint_names", [*CYLINDER_NAMES[:2], "bucket_joint"])),
                         "unknown name"),
    "missing joint name": (_set(lambda m: setattr(m, "joint_names", list(CYLINDER_NAMES[:2]))), "missing"),
    "mismatched array length": (_set(lambda m: setattr(_point(m, 2), "positions", _point(m, 2).positions[:2])),
                                "points[2].positions"),
    "NaN velocity": (_set(lambda m: _point(m, 4).velocities.__setitem__(1, math.nan)), "points[4].velocities[1]"),
    "inf acceleration": (_set(lambda m: _point(m, 4).accelerations.__setitem__(0, math.inf)),
                         "points[4].accelerations[0]"),
    "repeated time_from_start": (_set(lambda m: setattr(_point(m, 3), "time_from_start",
                                                        copy.deepcopy(_point(m, 2).time_from_start))),
                                 "time_from_start[3]"),
    "single point": (_set(lambda m: setattr(m, "points", m.points[:1])), "at least 2"),
    "length beyond its stroke": (_set(lambda m: _point(m, 3).positions.__setitem__(
        1, cylinders.stroke_limits(ARM)[1][1] + 0.05)), "stroke"),
}

FORCE_CASES = {
    "NaN effort": (_set(lambda m: _point(m, 1).effort.__setitem__(2, math.nan)), "points[1].effort[2]"),
    "inf effort": (_set(lambda m: _point(m, 0).effort.__setitem__(0, -math.inf)), "points[0].effort[0]"),
    "no initial lengths": (_set(lambda m: setattr(_point(m, 0), "positions", [])), "points[0].positions"),
    "missing joint name": (_set(lambda m: setattr(m, "joint_names", list(CYLINDER_NAMES[1:]))), "missing"),
}


# --------------------------------------------------------------------------------------------- harness
class LogWatch:
    """New lines of a node's log since the last call (the node's stderr/stdout, see ProcessGraph)."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset = path, 0

    def new_lines(self) -> list[str]:
        data = self.path.read_bytes()
        lines, self.offset = data[self.offset:].decode(errors="replace").splitlines(), len(data)
        return lines


def error_lines(lines: list[str]) -> list[str]:
    return [line for line in lines if "ERROR" in line]


def wait_for_error(graph: ProcessGraph, log: LogWatch, what: str) -> str:
    """The one error line the node logs for a rejected message (waits with a deadline)."""
    seen: list[str] = []

    def logged() -> list[str]:
        seen.extend(log.new_lines())
        return error_lines(seen)

    errors = graph.wait_until(logged, DEADLINE_S, f"an error line about {what}")
    assert len(errors) == 1, errors
    assert "Traceback" not in "\n".join(seen)
    return errors[0]


@pytest.fixture(scope="module")
def ik_graph(tmp_path_factory):
    logs = tmp_path_factory.mktemp("ik_solver")
    with ProcessGraph(logs) as graph, Probe(graph.domain_id) as probe:
        node = graph.start("ik_solver", {})
        trajectories_seen = probe.subscribe("cylinder_trajectory")
        yield graph, probe, LogWatch(node.log_path), trajectories_seen


def _expected_lengths(profile: str) -> np.ndarray:
    return motion_of(good_path(profile)).c


def _answers_good_path(graph: ProcessGraph, probe: Probe, seen: list, profile: str) -> None:
    count = len(seen)
    probe.publish("bucket_tip_path", path_msg(good_path(profile)))
    graph.wait_until(lambda: len(seen) > count, DEADLINE_S, "cylinder_trajectory for a good path")
    positions = np.array([p.positions for p in seen[-1].points], dtype=np.float64)
    np.testing.assert_allclose(positions, _expected_lengths(profile), rtol=0.0, atol=1e-9)


def _latched_now(graph: ProcessGraph) -> object:
    """What a late-joining transient_local subscriber of cylinder_trajectory receives now."""
    with Probe(graph.domain_id, name="late_joiner") as late:
        got = late.subscribe("cylinder_trajectory")
        graph.wait_until(lambda: got, DEADLINE_S, "the latched cylinder_trajectory")
        return got[-1]


@pytest.mark.xdist_group("bad_messages_ik_solver")
@pytest.mark.parametrize("case", list(PATH_CASES))
def test_ik_solver_rejects_bad_bucket_tip_path(ik_graph, case: str) -> None:
    graph, probe, log, seen = ik_graph
    if not seen:
        _answers_good_path(graph, probe, seen, "deep")
    log.new_lines()
    before = len(seen)
    last_valid = np.array([p.positions for p in seen[-1].points])
    mutate, named = PATH_CASES[case]
    probe.publish("bucket_tip_path", mutate(path_msg(good_path("medium"))))
    line = wait_for_error(graph, log, case)
    assert named in line and "bucket_tip_path" in line, line
    assert len(seen) == before, "something was published for a rejected path"
    latched = np.array([p.positions for p in _latched_now(graph).points])
    np.testing.assert_array_equal(latched, last_valid)
    graph.check_alive()
    _answers_good_path(graph, probe, seen, "shallow")


@pytest.fixture(scope="module")
def simulator_graphs(tmp_path_factory):
    """One simulator per condition, streaming fast (real_time_factor 0.0) at a low state rate."""
    graphs = {}
    with ProcessGraph(tmp_path_factory.mktemp("sim_mixed")) as mixed, \
            ProcessGraph(tmp_path_factory.mktemp("sim_force")) as force, \
            Probe(mixed.domain_id) as mixed_probe, Probe(force.domain_id) as force_probe:
        for condition, graph, probe in (("mixed", mixed, mixed_probe), ("force", force, force_probe)):
            node = graph.start("simulator", {"condition": condition, "state_rate_hz": STATE_RATE_HZ,
                                             "real_time_factor": 0.0})
            probe.subscribe("run_status")
            graph.wait_until(lambda p=probe: p.status("run_status"), DEADLINE_S, "run_status")
            graphs[condition] = (graph, probe, LogWatch(node.log_path))
        yield graphs


def _run_good(graph: ProcessGraph, probe: Probe, topic: str, msg) -> dict:
    run = probe.status("run_status")["run"]
    probe.publish(topic, msg)
    return graph.wait_until(lambda: (s := probe.status("run_status"))["run"] == run + 1
                            and s["state"] == "complete" and s, DEADLINE_S, f"a completed run after {topic}")


def _check_rejected(graph: ProcessGraph, probe: Probe, log: LogWatch, topic: str, bad, named: str,
                    good) -> None:
    status = probe.status("run_status")
    if status["run"] == 0:
        status = _run_good(graph, probe, topic, good)
    log.new_lines()
    probe.publish(topic, bad)
    line = wait_for_error(graph, log, named)
    assert named in line and topic in line, line
    after = graph.wait_until(lambda: (s := probe.status("run_status"))["rejected"] > status["rejected"] and s,
                             DEADLINE_S, "run_status counting the rejection")
    assert after["run"] == status["run"], "a rejected message started a run"
    assert after["published"] == status["published"], "a rejected message published state"
    assert named in after["error"]
    graph.check_alive()
    done = _run_good(graph, probe, topic, good)
    assert done["samples"] == status["samples"] and done["sim_time"] > status["sim_time"]


#: The simulator's two inputs: condition, topic, bad cases, builder of a good message.
SIMULATOR_INPUTS = {
    "cylinder_trajectory": ("mixed", TRAJECTORY_CASES, lambda: cylinder_trajectory_msg("medium")),
    "force_command": ("force", FORCE_CASES, lambda: force_command_msg("medium")),
}


@pytest.mark.xdist_group("bad_messages_simulator")
@pytest.mark.parametrize(("topic", "case"), [(topic, case) for topic, (_, cases, _) in SIMULATOR_INPUTS.items()
                                             for case in cases])
def test_simulator_rejects_bad_input(simulator_graphs, topic: str, case: str) -> None:
    condition, cases, good_message = SIMULATOR_INPUTS[topic]
    graph, probe, log = simulator_graphs[condition]
    mutate, named = cases[case]
    good = good_message()
    _check_rejected(graph, probe, log, topic, mutate(good), named, good)


@pytest.mark.xdist_group("bad_messages_simulator")
def test_bad_trajectory_during_a_run_does_not_abort_it(tmp_path: Path) -> None:
    """The last valid state is the running run: a rejected trajectory (here one past a stroke, which only
    the model can detect) arriving mid-run must not abort it."""
    with ProcessGraph(tmp_path) as graph, Probe(graph.domain_id) as probe:
        node = graph.start("simulator", {"state_rate_hz": STATE_RATE_HZ, "real_time_factor": 1.0})
        probe.subscribe("run_status")
        log = LogWatch(node.log_path)
        good = cylinder_trajectory_msg("medium", RUN_IN_WALL_TIME_S)
        probe.publish("cylinder_trajectory", good)
        graph.wait_until(lambda: (s := probe.status("run_status")) and s["state"] == "running",
                         DEADLINE_S, "the run to start")
        mutate, named = TRAJECTORY_CASES["length beyond its stroke"]
        probe.publish("cylinder_trajectory", mutate(good))
        wait_for_error(graph, log, named)
        try:
            final = graph.wait_until(lambda: (s := probe.status("run_status"))["state"] == "complete" and s,
                                     DEADLINE_S, "the first run to complete")
        except GraphError as exc:
            pytest.fail(f"{exc}; last run_status {json.dumps(probe.status('run_status'))}")
        assert final["run"] == 1
        assert final["sent"] == final["samples"]


def test_mutations_are_single_and_named() -> None:
    """Each mutation changes the good message (a case that does not would pass vacuously)."""
    cases = [(PATH_CASES, path_msg(good_path("medium"))), (TRAJECTORY_CASES, cylinder_trajectory_msg("medium")),
             (FORCE_CASES, force_command_msg("medium"))]
    for table, good in cases:
        for name, (mutate, _) in table.items():
            assert mutate(good) != good, name
