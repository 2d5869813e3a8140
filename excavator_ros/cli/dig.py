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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from excavator_ros.cli import graph, report
from excavator_ros.cli.errors import (  # noqa: F401  (load_cli_config is imported from here by cli/sweep.py)
    RUN_FAILED_EXIT,
    CliError,
    add_config_argument,
    existing_file,
    load_cli_arm,
    load_cli_config,
    make_new_dir,
    one_line,
    positive_number,
    reading_input,
    require_new_dir,
)
from excavator_ros.model import pipeline, trajectories
from excavator_ros.model.analysis import RunSeries
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import CYLINDER_NAMES, default_config_path

BAG_DIR = "bag"
REPORT_DIR = "report"
LOG_DIR = "logs"
#: Deadline of a run: this much for the graph to start, plus this much per second of digging time.
STARTUP_ALLOWANCE_S = 60.0
TIMEOUT_PER_DIG_SECOND = 10.0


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
    if request.duration_s is not None:
        with reading_input("--duration", request.duration_s):
            trajectories.check_duration(arm.cfg, request.duration_s)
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
    what.add_argument("--profile", choices=trajectories.PROFILES, default=None,
                      help="paper path of section 3.1 (default: config digging.standard_profile)")
    what.add_argument("--path", metavar="FILE", default=None, type=Path,
                      help="tip path file instead: CSV with header t,x,z,pitch or YAML (docs/cli.md)")
    parser.add_argument("--duration", type=positive_number("s"), default=None, metavar="S",
                        help="digging time (default: config digging.standard_duration_s; with --path it must "
                             "match the file)")
    parser.add_argument("--condition", choices=pipeline.CONDITIONS, default="mixed",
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
        line += f", drift {summary['drift_m']:.3g} m"
    print(line + ")")
    return 0


def force_command_message(model: pipeline.DigResult):
    """The ``force_command`` of a force run: the mixed ``model`` run's cylinder forces, one point per
    sample, its initial cylinder lengths and rates on the first point (nodes.common.force_command_message)."""
    from excavator_ros.nodes.common import force_command_message as build   # rclpy: only when digging

    return build(CYLINDER_NAMES, model.t, model.cylinder_force, model.c[0], model.cd[0])


def default_timeout_s(duration_s: float) -> float:
    """How long a run may take at real_time_factor 0 before it is given up: generous on a loaded machine."""
    return STARTUP_ALLOWANCE_S + TIMEOUT_PER_DIG_SECOND * duration_s


def dig_through_graph(arm: Arm, request: DigRequest, model: pipeline.DigResult, out: Path,
                      options: GraphOptions) -> DigOutcome:
    """Create ``out``, dig through the node graph into ``out/bag`` (cli/graph.run_dig: simulator at
    real_time_factor 0, its own ROS domain), then write ``out/report`` from that bag.

    ``model`` is the pure-model mixed run of the same path (:func:`check_dig`); for a force run its
    cylinder forces are the open-loop command. A node that dies or a deadline that passes: CliError,
    exit code 1 (the graph is stopped and the bag closed first, by graph.run_dig).
    """
    make_new_dir("--out", out)
    bag, report_dir, logs = out / BAG_DIR, out / REPORT_DIR, out / LOG_DIR
    metadata = {"profile": model.profile, "duration_s": model.duration_s, "condition": request.condition}
    print(f"dig: {model.profile}, {model.duration_s:g} s, {request.condition} condition: "
          f"starting the node graph (logs in {logs})", flush=True)
    try:
        graph.run_dig(
            bag, logs, condition=request.condition, profile=request.profile or "",
            duration_s=request.duration_s or 0.0,
            path_file=None if request.path_file is None else request.path_file.absolute(),
            config_file=options.config_path, state_rate_hz=options.state_rate_hz, real_time_factor=0.0,
            force_command=force_command_message(model) if request.condition == "force" else None,
            metadata=metadata, timeout_s=options.timeout_s or default_timeout_s(model.duration_s))
    except graph.GraphError as exc:
        raise CliError("dig", out, one_line(exc), exit_code=RUN_FAILED_EXIT) from exc
    print(f"dig: bag {bag} recorded; writing the report", flush=True)
    series = report.read_bag_series(bag, arm)
    summary = report.write_report(series, arm, report_dir)
    return DigOutcome(bag=bag, report=report_dir, series=series, summary=summary)
