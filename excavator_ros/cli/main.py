"""``excavator``: the command line of excavator_ros (see docs/cli.md).

Subcommands::

    excavator dig --profile medium --duration 7.5 --out runs/dig1     one dig through the ROS node graph
    excavator report BAG --out DIR                                     the report of any recorded bag
    excavator study --out DIR                                          the paper's two studies (Figs 10-12)
    excavator sweep SPEC.yaml --out DIR                                parameter sweep of the offline model
    excavator optimize --out DIR                                       energy- or peak-power-optimal path
    excavator urdf --out FILE [--force]                                write the URDF generated from the config
    excavator bag-repair DIR                                           make an interrupted bag readable

Every user error exits non-zero (2 for usage and input errors) with one line on stderr,
``excavator: error: <input> <value>: <what is wrong>``, and no traceback; nothing that exists is overwritten.
"""
from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import NoReturn

from excavator_ros.cli import dig, optimize, report, study, sweep
from excavator_ros.cli.errors import (
    INTERRUPTED_EXIT,
    USAGE_EXIT,
    CliError,
    existing_dir,
    reading_input,
    require_new_file,
)
from excavator_ros.model import heap

PROG = "excavator"

_INVALID_CHOICE = re.compile(r"^argument (?P<name>[^:]+): invalid choice: (?P<value>'[^']*') \((?P<rest>.*)\)$")
_ARGUMENT = re.compile(r"^argument (?P<name>[^:]+): (?P<rest>.*)$")


def _one_line_usage_error(message: str) -> str:
    """argparse's message rewritten as ``<input> <value>: <what is wrong>`` where it names a value."""
    if match := _INVALID_CHOICE.match(message):
        return f"{match['name']} {match['value']}: invalid choice ({match['rest']})"
    if match := _ARGUMENT.match(message):
        return f"{match['name']} {match['rest']}"
    return message


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are a single ``excavator: error: ...`` line and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(USAGE_EXIT, f"{PROG}: error: {_one_line_usage_error(message)}\n")


def _run_urdf(args: argparse.Namespace) -> int:
    from excavator_ros.model.urdf import write_urdf

    out = require_new_file("--out", args.out, force=args.force)
    cfg = dig.load_cli_config(args.config)
    with reading_input("--out", out):
        write_urdf(cfg, out)
    print(f"wrote {out}")
    return 0


def _run_bag_repair(args: argparse.Namespace) -> int:
    from excavator_ros.io.bags import repair

    bag = existing_dir("BAG_DIR", args.bag)
    with reading_input("BAG_DIR", bag):
        result = repair(bag)
    print(result if isinstance(result, str) else f"repaired {bag}")
    return 0


def _add_urdf(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("urdf", help="write the URDF generated from the config",
                            description="Write the URDF of the arm generated from config/excavator.yaml.")
    parser.add_argument("--out", required=True, metavar="FILE", help="URDF file to write")
    parser.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    dig.add_config_argument(parser)
    parser.set_defaults(run=_run_urdf)


def _add_bag_repair(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("bag-repair", help="make an interrupted or truncated bag readable",
                            description="Rebuild the metadata of a rosbag2 folder whose recorder died.")
    parser.add_argument("bag", metavar="BAG_DIR", help="rosbag2 folder (with its .mcap file)")
    parser.set_defaults(run=_run_bag_repair)


def build_parser() -> argparse.ArgumentParser:
    """The ``excavator`` argument parser with every subcommand."""
    parser = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)
    adders: Sequence[Callable[[argparse._SubParsersAction], None]] = (
        dig.add_parser, report.add_parser, study.add_parser, sweep.add_parser, optimize.add_parser, _add_urdf,
        _add_bag_repair)
    for add in adders:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``excavator`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    heap.keep_heap()                   # the vectorised model reuses its heap pages (model/heap.py)
    previous = _interrupt_on_termination()
    try:
        return args.run(args)
    except CliError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return INTERRUPTED_EXIT
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _interrupt_on_termination() -> dict:
    """SIGTERM and SIGHUP (a closed terminal) end a command as Ctrl-C does (KeyboardInterrupt): the node
    graph, whose processes have a process group of their own, is then stopped in order and its bag
    closed. Returns the handlers it replaced (none off the main thread, where Python sets no handler)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {signum: signal.signal(signum, signal.default_int_handler) for signum in (signal.SIGTERM, signal.SIGHUP)}


if __name__ == "__main__":
    sys.exit(main())
