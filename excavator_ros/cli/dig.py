"""``excavator dig``: one dig through the ROS node graph, recorded to a bag, then reported.

::

    excavator dig --profile medium --duration 7.5 --out runs/dig1
    excavator dig --path my_path.csv --condition force --out runs/dig2

Before anything starts, every input is checked: the config, the path (the pure model runs it once,
:func:`pipeline.run_dig`, so a point out of reach or past a cylinder stroke is named before a node is
launched) and the output folder, which must not exist. Then :mod:`excavator_ros.cli.graph` starts the
simulator, trajectory_generator, ik_solver and bag_recorder as separate processes on an isolated ROS domain;
the command waits for ``run_status`` ``complete`` (with a timeout), stops the graph with SIGINT, and writes::

    DIR/bag/       the rosbag2 (MCAP) of every topic of docs/architecture.md
    DIR/report/    the report of that bag (excavator report), summary.json with drift_m for force runs

``--condition force`` (section 2, condition a): the mixed condition of the same path is solved first with
the pure model (cylinder forces that realise the path, eq. (4) soil load), and those forces drive the
simulator open loop through ``force_command``; ``drift_m`` in summary.json is how far the tip ends up from
the commanded path.

SIGINT (Ctrl-C): the graph is stopped, the bag closed and readable, exit code 130. A node that dies: one
error line, exit code 1.
"""
from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from excavator_ros.cli import report
from excavator_ros.cli.errors import (  # noqa: F401  (add_config_argument ... are used by sweep/optimize too)
    CliError,
    add_config_argument,
    existing_file,
    load_cli_arm,
    load_cli_config,
    make_new_dir,
    positive_number,
    reading_input,
    require_new_dir,
)
from excavator_ros.model import pipeline
from excavator_ros.model.analysis import RunSeries
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import default_config_path

CONDITIONS = ("mixed", "force")
PROFILES = ("deep", "medium", "shallow")


# --------------------------------------------------------------------------------------------------
# One dig: inputs checked by the pure model, then the node graph
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DigRequest:
    """What to dig: a paper profile or a path file, its duration (None: the config's / the file's), the
    simulation condition."""

    profile: str | None
    duration_s: float | None
    condition: str
    path_file: Path | None


@dataclass(frozen=True)
class GraphOptions:
    """How the node graph runs: state rate (Hz, None: the simulator's default), run timeout (s, None:
    from the duration), the config file every node reads."""

    state_rate_hz: float | None
    timeout_s: float | None
    config_path: Path


@dataclass(frozen=True)
class DigOutcome:
    """A finished dig: the series read back from its bag and the report's summary."""

    bag: Path
    report: Path
    series: RunSeries
    summary: dict[str, Any]


def _input_of(request: DigRequest) -> tuple[str, object]:
    """The command-line input a path problem is blamed on."""
    if request.path_file is not None:
        return "--path", request.path_file
    return "--profile", request.profile


def check_dig(arm: Arm, request: DigRequest) -> pipeline.DigResult:
    """Run the dig once with the pure model (pipeline.run_dig, mixed condition): every point in reach and
    inside the cylinder strokes. The result is the reference of a force run. One line naming the input
    (--path or --profile) when the path cannot be dug."""
    name, value = _input_of(request)
    if request.path_file is not None:
        existing_file("--path", request.path_file)
    with reading_input(name, value):
        return pipeline.run_dig(arm, request.profile or arm.cfg.digging.standard_profile, request.duration_s,
                                path=request.path_file, condition="mixed")


def add_graph_arguments(parser: argparse.ArgumentParser) -> None:
    """``--state-rate HZ`` and ``--timeout S`` (dig and study)."""
    parser.add_argument("--state-rate", type=positive_number("Hz"), default=None, metavar="HZ",
                        help="rate of the simulator's state topics (default: the simulator's state_rate_hz)")
    parser.add_argument("--timeout", type=positive_number("s"), default=None, metavar="S",
                        help="give up on a run that has not completed after S seconds "
                             "(default: 60 s + 10 x the dig duration)")


def graph_options(args: argparse.Namespace) -> GraphOptions:
    """GraphOptions from the parsed arguments (the config path every node reads)."""
    config = default_config_path() if args.config is None else Path(args.config)
    return GraphOptions(state_rate_hz=args.state_rate, timeout_s=args.timeout, config_path=config.absolute())


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``excavator dig``."""
    parser = sub.add_parser("dig", help="one dig through the ROS node graph: bag + report",
                            description=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n", 2)[2],
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--profile", choices=PROFILES, default=None,
                      help="paper path of section 3.1 (default: config digging.standard_profile)")
    what.add_argument("--path", metavar="FILE", default=None, type=Path,
                      help="tip path file instead: CSV with header t,x,z,pitch or YAML (docs/cli.md)")
    parser.add_argument("--duration", type=positive_number("s"), default=None, metavar="S",
                        help="digging time (default: config digging.standard_duration_s; with --path it must "
                             "match the file)")
    parser.add_argument("--condition", choices=CONDITIONS, default="mixed",
                        help="mixed: cylinder lengths prescribed, forces solved (default); force: the mixed "
                             "forces drive the simulator open loop (reports drift_m)")
    parser.add_argument("--out", required=True, metavar="DIR", help="run folder to create (must not exist)")
    add_graph_arguments(parser)
    add_config_argument(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """``excavator dig``: check every input, then dig through the graph."""
    out = require_new_dir("--out", args.out)
    arm = load_cli_arm(args.config)
    request = DigRequest(profile=args.profile, duration_s=args.duration, condition=args.condition,
                         path_file=args.path)
    model = check_dig(arm, request)
    outcome = dig_through_graph(arm, request, model, out, graph_options(args))
    summary = outcome.summary
    line = (f"report: {outcome.report} ({summary['samples']} samples, peak power "
            f"{summary['peak_power_W']['total'] / 1e3:.1f} kW, energy {summary['energy_J']['total'] / 1e3:.1f} kJ")
    if summary.get("drift_m") is not None:
        line += f", drift {summary['drift_m']:.4f} m"
    print(line + ")")
    return 0


def dig_through_graph(arm: Arm, request: DigRequest, model: pipeline.DigResult, out: Path,
                      options: GraphOptions) -> DigOutcome:
    """PLACEHOLDER until cli/graph.py lands."""
    raise CliError("graph", "excavator_ros.cli.graph", "not available yet", exit_code=1)
