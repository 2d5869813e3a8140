"""User errors of the ``excavator`` command: one line, naming the input, its value and what is wrong.

Every subcommand turns a bad input into :class:`CliError`; ``main`` prints it as
``excavator: error: <input> <value>: <what is wrong>`` and exits with its code (2 for usage and input
errors, 1 for a run that failed, 130 for an interrupted one) -- never a traceback.

Outputs are never overwritten: :func:`require_new_dir` and :func:`require_new_file` refuse a path that
already exists, before any work starts, and name a parent folder that is missing or not writable.
"""
from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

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
        raise CliError(input_name, value, one_line(exc)) from exc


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
