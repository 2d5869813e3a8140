"""Fixtures of the process-level ROS tests: real node processes (excavator_ros.cli.graph.ProcessGraph, one
leased ROS_DOMAIN_ID each, localhost discovery) and probe nodes in the test process on the same domain."""
from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from excavator_ros.cli.graph import Probe, ProcessGraph
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
#: Longest wait for anything a node should do (process start + import + work on 2 busy cores).
DEADLINE_S = 60.0


@pytest.fixture(scope="session")
def arm() -> Arm:
    return Arm.from_config(load_config())


@pytest.fixture
def graph(tmp_path: Path) -> Iterator[ProcessGraph]:
    with ProcessGraph(tmp_path / "logs") as g:
        yield g


@pytest.fixture
def probe_factory(graph: ProcessGraph) -> Iterator[Callable[..., Probe]]:
    probes: list[Probe] = []

    def make(name: str = "test_probe", namespace: str = "") -> Probe:
        probes.append(Probe(graph.domain_id, name=name, namespace=namespace))
        return probes[-1]
    yield make
    # nodes that exited on their own or after SIGINT (a SIGKILLed one never announces its removal)
    stopped = [node.name for node in graph.nodes.values() if (code := node.popen.poll()) is not None and code >= 0]
    for probe in probes:
        probe.wait_departed(stopped)       # not torn down while handling their removal (ProcessGraph.stop)
        probe.close()


@pytest.fixture
def probe(probe_factory) -> Probe:
    return probe_factory()


def wait_for(graph: ProcessGraph, condition: Callable[[], object], what: str, timeout_s: float = DEADLINE_S):
    """Wait (with a deadline, watching the node processes) until ``condition()`` is truthy; returns it."""
    return graph.wait_until(condition, timeout_s, what)


def wait_for_log(graph: ProcessGraph, name: str, text: str, count: int = 1, timeout_s: float = DEADLINE_S) -> list[str]:
    """Wait until ``text`` appears ``count`` times in the log of node ``name``; returns those lines."""
    path = graph.nodes[name].log_path

    def lines() -> list[str]:
        found = [ln for ln in path.read_text(errors="replace").splitlines() if text in ln]
        return found if len(found) >= count else []
    return wait_for(graph, lines, f"{count} x {text!r} in {path.name}", timeout_s)


def stop_all_cleanly(graph: ProcessGraph) -> None:
    """SIGINT every node and require exit code 0 from each."""
    codes = graph.stop()
    assert codes and all(code == 0 for code in codes.values()), codes
