"""``excavator sweep SPEC.yaml --out DIR [--scheduler tcp://HOST:PORT] [--workers N]`` (issue 8).

Runs the offline model (:func:`excavator_ros.model.sweep.evaluate_point`, i.e. run_dig: path ->
displacement -> Alekseeva soil load, eq. (4) -> mixed condition -> power and energy, eqs. (5)-(6)) at every
point of a sweep spec (docs/studies.md) on Dask: a LocalCluster of ``N`` single-threaded worker processes
by default, or the cluster whose scheduler ``--scheduler`` names (its workers must import excavator_ros
and read the same ``--config`` path).

The folder DIR::

    sweep.json            the normalised spec and the config it ran on (a rerun must match both: the spec
                          and the SHA-256 of the config file)
    points/<id>.json      one row per finished point, written as the point finishes (never rewritten)
    runs.jsonl            one line when a run starts and one when it ends (points, evaluated, failed)
    results.parquet       every row of the spec, merged at the end (results.csv without pyarrow)
    <metric>_vs_<key>.png energy and peak power against each swept parameter

Rerunning with the same DIR skips the points that have a file in points/ (identity: the hash of the
point's values), so a killed sweep loses only the points in flight. A point the model rejects keeps its
error text in the ``error`` column; ``run`` names the run that evaluated each row.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import json
import logging
import os
import re
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from excavator_ros.cli.dig import add_config_argument, load_cli_config
from excavator_ros.cli.errors import (
    RUN_FAILED_EXIT,
    CliError,
    existing_file,
    make_new_dir,
    one_line,
    reading_input,
    require_new_dir,
)
from excavator_ros.model.sweep import (
    ERROR_COLUMN,
    ID_COLUMN,
    SweepSpec,
    config_keys,
    evaluate_point,
    parse_spec,
    point_id,
)

RECORD_FILE = "sweep.json"
POINTS_DIR = "points"
RUN_LOG = "runs.jsonl"
RESULTS_STEM = "results"
RUN_COLUMN = "run"
#: The metrics plotted against every swept parameter (summary.json keys, flattened) and their axis titles.
PLOTTED_METRICS = {"energy_J.total": "total energy (J)", "peak_power_W.total": "peak total power (W)"}
#: Most lines (one per combination of the other swept parameters' values) a plot draws with a legend.
MAX_LEGEND_GROUPS = 8
DEFAULT_WORKERS = 2


@dataclass(frozen=True)
class SweepOutcome:
    """What one ``excavator sweep`` run did."""

    run: int
    points: int
    skipped: int          # already in points/ from an earlier run
    evaluated: int        # evaluated now (failed ones included)
    failed: int           # evaluated now, with an error row
    lost: tuple[str, ...] # points whose task died on the cluster (not recorded; a rerun retries them)
    results: Path


# ------------------------------------------------------------------------------------------ the folder
def _config_digest(config_path: Path) -> str:
    return hashlib.sha256(config_path.read_bytes()).hexdigest()


def sweep_record(spec: SweepSpec, config_path: Path) -> dict[str, Any]:
    """What sweep.json records: the normalised spec, the config path and the SHA-256 of its content."""
    return {"spec": spec.to_dict(), "config": str(config_path.resolve()), "config_sha256": _config_digest(config_path)}


def prepare_out_dir(out: str | os.PathLike[str], record: Mapping[str, Any]) -> Path:
    """A new sweep folder, or the folder of an earlier run of the same spec and config (to resume it)."""
    out = Path(out)
    record_path = out / RECORD_FILE
    if not out.exists():
        make_new_dir("--out", require_new_dir("--out", out))
        (out / POINTS_DIR).mkdir()
        record_path.write_text(json.dumps(record, indent=2) + "\n")
        return out
    if not out.is_dir():
        raise CliError("--out", out, "is not a directory")
    if not record_path.is_file():
        raise CliError("--out", out, f"exists but is not a sweep folder (no {RECORD_FILE}); choose a new folder")
    with reading_input("--out", record_path):
        earlier = json.loads(record_path.read_text())
    if any(earlier.get(key) != json.loads(json.dumps(record[key])) for key in ("spec", "config_sha256")):
        raise CliError("--out", out, f"holds a sweep of another spec or config (see {record_path}); "
                                     "choose a new folder")
    return out


def _write_atomic(path: Path, text: str) -> None:
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text)
    os.replace(partial, path)


def _done_rows(points_dir: Path) -> dict[str, dict[str, Any]]:
    """The rows of points/ by point id; an unreadable file is named (delete it to recompute the point)."""
    rows = {}
    for path in points_dir.glob("*.json"):
        with reading_input("--out", path):
            rows[path.stem] = json.loads(path.read_text())
    return rows


def _append_log(out: Path, entry: Mapping[str, Any]) -> None:
    with open(out / RUN_LOG, "a", encoding="utf-8") as log:
        log.write(json.dumps(dict(entry)) + "\n")


def read_log(out: Path) -> list[dict[str, Any]]:
    """The run log of a sweep folder: one dict per line (``event`` is "start" or "end")."""
    path = out / RUN_LOG
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# ---------------------------------------------------------------------------------------------- Dask
@contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """A Dask client: on the cluster at ``scheduler``, else on a LocalCluster of single-threaded processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise CliError("--scheduler", scheduler, f"cannot connect: {one_line(exc)}") from exc
        with client:
            yield client
        return
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


@dataclass
class _Tally:
    """Counts of the points a run has evaluated so far (kept when the run is interrupted)."""

    evaluated: int = 0
    failed: int = 0
    lost: list[str] = field(default_factory=list)


def _evaluate_on_cluster(client: Any, points: Sequence[Mapping[str, Any]], config: str, run: int,
                         points_dir: Path, tally: _Tally) -> None:
    """Evaluate ``points`` on the cluster, writing each row to points/ as soon as it finishes."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    futures = client.map(evaluate_point, list(points), config_path=config)
    with tqdm(total=len(futures), desc="sweep", unit="point") as bar:
        for future in as_completed(futures):
            if future.status == "finished":
                row = {**future.result(), RUN_COLUMN: run}
                _write_atomic(points_dir / f"{row[ID_COLUMN]}.json", json.dumps(row) + "\n")
                tally.evaluated += 1
                tally.failed += bool(row[ERROR_COLUMN])
            else:
                tally.lost.append(one_line(future.exception()))
            future.release()
            bar.update()


# ------------------------------------------------------------------------------------------ the output
def _columns(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> list[str]:
    head = [ID_COLUMN, *parameters, ERROR_COLUMN, RUN_COLUMN]
    rest = [name for row in rows for name in row if name not in head]
    return head + list(dict.fromkeys(rest))


def write_results(out: Path, rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> Path:
    """All rows as DIR/results.parquet (results.csv when pyarrow is missing); a missing metric is null."""
    columns = _columns(rows, parameters)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        path = out / f"{RESULTS_STEM}.csv"
        partial = path.with_name(f".{path.name}.partial")
        with open(partial, "w", newline="", encoding="utf-8") as stream:
            writer = csv.DictWriter(stream, fieldnames=columns)
            writer.writeheader()
            for row in rows:
                writer.writerow({name: json.dumps(row[name]) if isinstance(row.get(name), list) else row.get(name)
                                 for name in columns})
        os.replace(partial, path)
        return path

    def column(name: str) -> Any:
        values = [row.get(name) for row in rows]
        try:
            return pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):       # mixed kinds (e.g. a bad string value): text
            return pa.array([None if value is None else str(value) for value in values])

    path = out / f"{RESULTS_STEM}.parquet"
    partial = path.with_name(f".{path.name}.partial")
    pq.write_table(pa.table({name: column(name) for name in columns}), partial)
    os.replace(partial, path)
    return path


def read_results(path: Path) -> list[dict[str, Any]]:
    """The rows of a results.parquet (or results.csv, as text) written by :func:`write_results`."""
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with open(path, newline="", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def _file_safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _label(value: Any) -> str:
    return json.dumps(value) if isinstance(value, list) else str(value)


def plot_metrics(out: Path, rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> list[Path]:
    """One PNG per swept parameter: each plotted metric against it (numbers on a scale, else categories).

    Points that share the values of the other swept parameters are joined by a line (up to
    ``MAX_LEGEND_GROUPS`` groups; more are drawn as plain markers).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    good = [row for row in rows if not row[ERROR_COLUMN] and all(m in row for m in PLOTTED_METRICS)]
    written = []
    for key in parameters if good else ():
        numeric = all(isinstance(row[key], (int, float)) and not isinstance(row[key], bool) for row in good)
        categories = list(dict.fromkeys(_label(row[key]) for row in good))
        others = [name for name in parameters if name != key]
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for row in good:
            groups.setdefault(", ".join(f"{name}={_label(row[name])}" for name in others), []).append(row)
        joined = len(groups) <= MAX_LEGEND_GROUPS
        figure, axes = plt.subplots(1, len(PLOTTED_METRICS), figsize=(5.5 * len(PLOTTED_METRICS), 4.0))
        for axis, (metric, title) in zip(axes, PLOTTED_METRICS.items()):
            for label, members in groups.items():
                members = sorted(members, key=lambda row: row[key] if numeric else categories.index(_label(row[key])))
                x = [row[key] if numeric else categories.index(_label(row[key])) for row in members]
                axis.plot(x, [row[metric] for row in members], "o-" if joined else "o", label=label or None)
            axis.set_xlabel(key)
            axis.set_ylabel(title)
            axis.grid(True, alpha=0.3)
            if not numeric:
                axis.set_xticks(range(len(categories)), categories)
            if joined and others:
                axis.legend(fontsize="small")
        figure.suptitle(f"sweep: {len(good)} points")
        figure.tight_layout()
        path = out / f"energy_power_vs_{_file_safe(key)}.png"
        figure.savefig(path, dpi=100)
        plt.close(figure)
        written.append(path)
    return written


# ------------------------------------------------------------------------------------------------ run
def run_sweep(spec: SweepSpec, out: Path, config_path: Path, scheduler: str | None = None,
              workers: int = DEFAULT_WORKERS) -> SweepOutcome:
    """Evaluate the spec's unfinished points on Dask, then merge every row and plot (``out`` prepared)."""
    points = spec.points()
    ids = [point_id(point) for point in points]
    points_dir = out / POINTS_DIR
    done = _done_rows(points_dir)
    todo = [point for point, pid in zip(points, ids) if pid not in done]
    run = 1 + sum(entry["event"] == "start" for entry in read_log(out))
    _append_log(out, {"event": "start", "run": run, "time": time.time(), "points": len(points),
                      "skipped": len(points) - len(todo)})
    tally, complete = _Tally(), False
    try:
        if todo:
            with dask_client(scheduler, workers) as client:
                _evaluate_on_cluster(client, todo, str(config_path.resolve()), run, points_dir, tally)
        complete = True
    finally:
        _append_log(out, {"event": "end", "run": run, "time": time.time(), "complete": complete,
                          "evaluated": tally.evaluated, "failed": tally.failed, "lost": len(tally.lost)})
    done = _done_rows(points_dir)
    rows = [done[pid] for pid in ids if pid in done]
    parameters = list(dict.fromkeys([*spec.fixed, *spec.swept_keys()]))
    results = write_results(out, rows, parameters)
    plot_metrics(out, rows, spec.swept_keys())
    return SweepOutcome(run, len(points), len(points) - len(todo), tally.evaluated, tally.failed, tuple(tally.lost),
                        results)


def _load_spec(spec_path: Path, config_path: Path) -> SweepSpec:
    try:
        raw = yaml.safe_load(spec_path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise CliError("SPEC", spec_path, f"not valid YAML: {one_line(exc)}") from exc
    with reading_input("SPEC", spec_path):
        return parse_spec(raw, config_keys(config_path))


def run(args: argparse.Namespace) -> int:
    """The ``excavator sweep`` handler: validate every input, then run (exit 1 if tasks were lost)."""
    from excavator_ros.model.config import default_config_path

    if args.workers < 1:
        raise CliError("--workers", args.workers, "must be an integer >= 1")
    load_cli_config(args.config)
    config_path = default_config_path() if args.config is None else Path(args.config)
    spec = _load_spec(existing_file("SPEC", args.spec), config_path)
    out = prepare_out_dir(args.out, sweep_record(spec, config_path))
    outcome = run_sweep(spec, out, config_path, args.scheduler, args.workers)
    print(f"sweep run {outcome.run}: {outcome.points} points, {outcome.skipped} already done, "
          f"{outcome.evaluated} evaluated ({outcome.failed} with an error row); results in {outcome.results}")
    if outcome.lost:
        raise CliError("--out", out, f"{len(outcome.lost)} points lost on the cluster (first: {outcome.lost[0]}); "
                                     "rerun the same command to retry them", exit_code=RUN_FAILED_EXIT)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``excavator sweep`` on the subcommand parsers of ``excavator``."""
    parser = sub.add_parser("sweep", help="parameter sweep of the offline model on Dask (docs/studies.md)",
                            description=__doc__.split("\n\n")[1])
    parser.add_argument("spec", metavar="SPEC", help="sweep spec (YAML): mode grid|random, parameters, fixed")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="sweep folder (created; an earlier run's folder of the same spec is resumed)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                        help="address of a running Dask scheduler (default: a LocalCluster on this machine)")
    parser.add_argument("--workers", type=int, default=DEFAULT_WORKERS, metavar="N",
                        help=f"LocalCluster worker processes, one thread each (default {DEFAULT_WORKERS})")
    add_config_argument(parser)
    parser.set_defaults(run=run)


#: The name the issue uses for the registration hook.
register = add_parser
