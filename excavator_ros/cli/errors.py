"""User errors of the ``excavator`` command: one line, naming the input, its value and what is wrong.

Every subcommand turns a bad input into :class:`CliError`; ``main`` prints it as
``excavator: error: <input> <value>: <what is wrong>`` and exits with its code (2 for usage and input
errors, 1 for a run that failed, 130 for an interrupted one) -- never a traceback.

It also reads the inputs every subcommand shares: ``--config FILE`` (:func:`load_cli_config`,
:func:`load_cli_arm`) and positive numbers (:func:`positive_number`).

Outputs are never overwritten: :func:`require_new_dir` and :func:`require_new_file` refuse a path that
already exists, before any work starts, and name a parent folder that is missing or not writable.
"""
from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from excavator_ros.model.arm import Arm
from excavator_ros.model.config import ConfigError, ExcavatorConfig, default_config_path, load_config

USAGE_EXIT = 2
RUN_FAILED_EXIT = 1
INTERRUPTED_EXIT = 130


class CliError(Exception):
    """A user-facing failure: ``<input> <value>: <problem>``."""

    def __init__(self, input_name: str, value: object, problem: str, exit_code: int = USAGE_EXIT) -> None:
        self.input_name = input_name
        self.value = value
        self.problem = problem
        self.exit_code = exit_code
        super().__init__(f"{input_name} {value}: {problem}")


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` folded onto one line (OSError: its strerror, not the errno tuple)."""
    if isinstance(exc, OSError) and exc.strerror:
        text = exc.strerror
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


@contextmanager
def reading_input(input_name: str, value: object) -> Iterator[None]:
    """Turn a ValueError (ConfigError, PathError, ReachError ...) or OSError raised while an input is
    read into a :class:`CliError` naming that input."""
    try:
        yield
    except CliError:
        raise
    except (ValueError, OSError) as exc:
        raise CliError(input_name, value, without_subject(one_line(exc), value)) from exc


def without_subject(text: str, value: object) -> str:
    """``text`` without a leading ``"<value>: "`` or ``"<word> <value>: "`` (the CliError names it already)."""
    return re.sub(rf"^(\w+ )?{re.escape(str(value))}: ", "", text, count=1)


def existing_file(input_name: str, path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if it is a readable file, else a CliError naming ``input_name``."""
    path = Path(path)
    if not path.exists():
        raise CliError(input_name, path, "no such file")
    if path.is_dir():
        raise CliError(input_name, path, "is a directory, expected a file")
    if not os.access(path, os.R_OK):
        raise CliError(input_name, path, "not readable")
    return path


def existing_dir(input_name: str, path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if it is a directory, else a CliError naming ``input_name``."""
    path = Path(path)
    if not path.exists():
        raise CliError(input_name, path, "no such directory")
    if not path.is_dir():
        raise CliError(input_name, path, "is not a directory")
    return path


def _writable_parent(input_name: str, path: Path) -> None:
    parent = path.absolute().parent
    if not parent.is_dir():
        raise CliError(input_name, path, f"parent folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CliError(input_name, path, f"parent folder {parent} is not writable")


def require_new_dir(input_name: str, path: str | os.PathLike[str]) -> Path:
    """Check (without creating it) that the output folder ``path`` can be made and does not exist yet."""
    path = Path(path)
    if path.exists() or path.is_symlink():
        raise CliError(input_name, path, "already exists; refusing to overwrite it (choose a new folder)")
    _writable_parent(input_name, path)
    return path


def require_new_file(input_name: str, path: str | os.PathLike[str], force: bool = False) -> Path:
    """Check that the output file ``path`` can be written; an existing one only with ``force``."""
    path = Path(path)
    if path.is_dir():
        raise CliError(input_name, path, "is a directory, expected a file")
    if path.exists() and not force:
        raise CliError(input_name, path, "already exists; refusing to overwrite it (use --force)")
    _writable_parent(input_name, path)
    return path


def make_new_dir(input_name: str, path: Path) -> Path:
    """Create the output folder checked by :func:`require_new_dir` (fails if it appeared meanwhile)."""
    try:
        path.mkdir()
    except FileExistsError as exc:
        raise CliError(input_name, path, "already exists; refusing to overwrite it (choose a new folder)") from exc
    except OSError as exc:
        raise CliError(input_name, path, one_line(exc)) from exc
    return path


# --------------------------------------------------------------------------------------------------
# Inputs shared by the subcommands (--config, positive numbers)
# --------------------------------------------------------------------------------------------------

def positive_number(unit: str) -> Callable[[str], float]:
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


def load_cli_config(path: str | os.PathLike[str] | None) -> ExcavatorConfig:
    """The validated configuration; a ConfigError becomes one line naming --config."""
    shown = default_config_path() if path is None else Path(path)
    if path is not None:
        existing_file("--config", shown)
    try:
        return load_config(shown)
    except ConfigError as exc:            # its message starts with the file name, given once here
        problem = str(exc).removeprefix(f"{exc.source}: ")
        raise CliError("--config", shown, " ".join(problem.split())) from exc


def load_cli_arm(path: str | os.PathLike[str] | None) -> Arm:
    """The Arm of the configuration given by ``--config``."""
    cfg = load_cli_config(path)
    with reading_input("--config", cfg.source):
        return Arm.from_config(cfg)
