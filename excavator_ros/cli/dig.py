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
from pathlib import Path

from excavator_ros.cli.errors import CliError, existing_file, reading_input

CONDITIONS = ("mixed", "force")
PROFILES = ("deep", "medium", "shallow")


# --------------------------------------------------------------------------------------------------
# Inputs shared by the subcommands
# --------------------------------------------------------------------------------------------------

def positive_number(unit: str):
    """argparse type: a finite number > 0 (the message gives the value and the unit)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: not a number") from None
        if not (math.isfinite(value) and value > 0.0):
            raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0 {unit}")
        return value
    parse.__name__ = f"number of {unit}"
    return parse


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` (default: the package's config/excavator.yaml)."""
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="excavator configuration (default: config/excavator.yaml of the package)")


def load_cli_config(path: str | os.PathLike[str] | None):
    """The validated configuration; a ConfigError becomes one line naming --config."""
    from excavator_ros.model.config import default_config_path, load_config

    shown = default_config_path() if path is None else Path(path)
    if path is not None:
        existing_file("--config", shown)
    with reading_input("--config", shown):
        return load_config(shown)


def load_cli_arm(path: str | os.PathLike[str] | None):
    """The Arm of the configuration given by ``--config``."""
    from excavator_ros.model.arm import Arm

    cfg = load_cli_config(path)
    with reading_input("--config", cfg.source):
        return Arm.from_config(cfg)
