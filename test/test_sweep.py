"""Parameter sweeps on Dask (issue 8): spec validation, distributed == serial, resume, failing points."""
from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from excavator_ros.cli import sweep as sweep_cli
from excavator_ros.cli.errors import CliError
from excavator_ros.model.config import default_config_path, load_config
from excavator_ros.model.sweep import (
    ERROR_COLUMN,
    ID_COLUMN,
    SpecError,
    config_keys,
    parse_spec,
    point_id,
    serial_rows,
)

pytestmark = pytest.mark.xdist_group("dask_sweep")   # one Dask LocalCluster at a time on the shared cores

CFG = load_config()
KEYS = config_keys()
#: A coarse path keeps each point quick; it is a config value like any other.
QUICK = {"digging.sample_rate_hz": CFG.digging.sample_rate_hz / 10.0}
BOOM_MASS = CFG.links.boom.mass_kg
DURATION = CFG.digging.standard_duration_s


def _grid(parameters: dict, fixed: dict | None = None) -> dict:
    return {"mode": "grid", "parameters": parameters, "fixed": {**QUICK, **(fixed or {})}}


def _same(a: object, b: object) -> bool:
    """Exact equality, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _assert_rows_equal(rows: list[dict], expected: list[dict]) -> None:
    assert [row[ID_COLUMN] for row in rows] == [row[ID_COLUMN] for row in expected]
    for row, reference in zip(rows, expected):
        for name, value in reference.items():
            assert _same(row[name], value), (reference[ID_COLUMN], name, row[name], value)
        extra = set(row) - set(reference) - {sweep_cli.RUN_COLUMN}
        assert all(row[name] is None for name in extra), extra      # metrics of other rows: null here


# ---------------------------------------------------------------------------------------------- specs
@pytest.mark.parametrize("raw, key", [
    ({"mode": "lattice", "parameters": {"duration": [5.0]}}, "mode"),
    ({"mode": "grid"}, "parameters"),
    ({"mode": "grid", "parameters": {"duration": 5.0}}, "parameters.duration"),
    ({"mode": "grid", "parameters": {"duration": []}}, "parameters.duration"),
    ({"mode": "grid", "parameters": {"duration": [5.0, 5.0]}}, "parameters.duration"),
    ({"mode": "grid", "parameters": {"links.boom.mas_kg": [1.0]}}, "parameters.links.boom.mas_kg"),
    ({"mode": "grid", "parameters": {"duration": [5.0]}, "samples": 3}, "samples"),
    ({"mode": "grid", "parameters": {"duration": [5.0]}, "fixed": {"duration": 6.0}}, "fixed.duration"),
    ({"mode": "grid", "parameters": {"duration": [5.0]}, "sampels": 3}, "sampels"),
    ({"mode": "random", "parameters": {"duration": {"low": 5.0, "high": 10.0}}}, "samples"),
    ({"mode": "random", "samples": 0, "seed": 1, "parameters": {"duration": {"low": 5.0, "high": 10.0}}},
     "samples"),
    ({"mode": "random", "samples": 3, "parameters": {"duration": {"low": 5.0, "high": 10.0}}}, "seed"),
    ({"mode": "random", "samples": 3, "seed": 1, "parameters": {"duration": {"low": 10.0, "high": 5.0}}},
     "parameters.duration"),
    ({"mode": "random", "samples": 3, "seed": 1, "parameters": {"duration": {"low": 5.0}}},
     "parameters.duration.high"),
    ({"mode": "random", "samples": 3, "seed": 1,
      "parameters": {"soil.sets.table2.k_s_Pa": {"low": 0.0, "high": 1.0, "log": True}}},
     "parameters.soil.sets.table2.k_s_Pa.low"),
])
def test_bad_spec_names_the_key(raw: dict, key: str) -> None:
    with pytest.raises(SpecError) as error:
        parse_spec(raw, KEYS)
    assert error.value.key == key
    assert str(error.value).startswith(f"{key}: ")
    assert "\n" not in str(error.value)


def test_grid_is_the_product_of_the_values_and_fixed_values_reach_every_point() -> None:
    spec = parse_spec(_grid({"duration": [5.0, 7.5, 10.0], "links.boom.mass_kg": [3.0e4, BOOM_MASS]}), KEYS)
    points = spec.points()
    assert len(points) == 6
    assert {(p["duration"], p["links.boom.mass_kg"]) for p in points} == {
        (d, m) for d in (5.0, 7.5, 10.0) for m in (3.0e4, BOOM_MASS)}
    assert all(p["digging.sample_rate_hz"] == QUICK["digging.sample_rate_hz"] for p in points)
    assert len({point_id(p) for p in points}) == 6


def test_random_points_are_reproducible_by_seed_and_inside_their_ranges() -> None:
    raw = {"mode": "random", "samples": 50, "seed": 3,
           "parameters": {"soil.sets.table2.k_s_Pa": {"low": 1.0, "high": 100.0, "log": True},
                          "duration": {"low": 5.0, "high": 10.0}, "profile": ["deep", "shallow"]}}
    first, again = parse_spec(raw, KEYS).points(), parse_spec(raw, KEYS).points()
    other = parse_spec({**raw, "seed": 4}, KEYS).points()
    assert first == again
    assert first != other
    assert all(1.0 <= p["soil.sets.table2.k_s_Pa"] <= 100.0 and 5.0 <= p["duration"] <= 10.0 for p in first)
    assert {p["profile"] for p in first} == {"deep", "shallow"}
    # log-uniform: about half of the draws below the geometric mean 10 (binomial, 50 draws: >= 12 is ~5 sigma)
    below = sum(p["soil.sets.table2.k_s_Pa"] < 10.0 for p in first)
    assert 12 <= below <= 38


def test_point_id_depends_on_the_values_not_their_order() -> None:
    a = {"duration": 5.0, "links.boom.mass_kg": BOOM_MASS}
    assert point_id(a) == point_id(dict(reversed(list(a.items()))))
    assert point_id(a) != point_id({**a, "duration": 5.0 + 1e-12})


# ---------------------------------------------------------------------------------------------- Dask
def _run(spec_raw: dict, out: Path, workers: int = 2) -> sweep_cli.SweepOutcome:
    spec = parse_spec(spec_raw, KEYS)
    config = default_config_path()
    sweep_cli.prepare_out_dir(out, sweep_cli.sweep_record(spec, config))
    return sweep_cli.run_sweep(spec, out, config, workers=workers)


def test_dask_sweep_equals_serial_and_records_a_failing_point(tmp_path: Path) -> None:
    raw = _grid({"duration": [0.8 * DURATION, DURATION, 1.2 * DURATION],
                 "links.boom.mass_kg": [0.9 * BOOM_MASS, BOOM_MASS, -BOOM_MASS]})
    outcome = _run(raw, tmp_path / "sweep")
    assert (outcome.points, outcome.skipped, outcome.evaluated, outcome.failed) == (9, 0, 9, 3)
    rows = sweep_cli.read_results(outcome.results)

    expected = serial_rows(parse_spec(raw, KEYS).points())
    _assert_rows_equal(rows, expected)
    failed = [row for row in rows if row[ERROR_COLUMN]]
    assert {row["links.boom.mass_kg"] for row in failed} == {-BOOM_MASS}
    assert all("ConfigError" in row[ERROR_COLUMN] and "links.boom.mass_kg" in row[ERROR_COLUMN] for row in failed)
    good = [row for row in rows if not row[ERROR_COLUMN]]
    assert len(good) == 6 and all(row["energy_J.total"] > 0.0 and row["peak_power_W.total"] > 0.0 for row in good)
    assert sorted(p.name for p in outcome.results.parent.glob("*.png")) == [
        "energy_power_vs_duration.png", "energy_power_vs_links.boom.mass_kg.png"]


def test_resumed_sweep_skips_finished_points(tmp_path: Path) -> None:
    raw = _grid({"profile": ["deep", "medium", "shallow"], "duration": [DURATION, 1.2 * DURATION]})
    out = tmp_path / "sweep"
    first = _run(raw, out)
    assert (first.run, first.evaluated, first.skipped) == (1, 6, 0)
    # As if the sweep had been killed with two points in flight: their files never got written.
    files = sorted((out / sweep_cli.POINTS_DIR).glob("*.json"))
    lost, kept = files[:2], files[2:]
    for path in lost:
        path.unlink()
    before = {path: (path.stat().st_mtime_ns, path.read_text()) for path in kept}

    second = _run(raw, out)
    assert (second.run, second.evaluated, second.skipped) == (2, 2, 4)
    assert {path: (path.stat().st_mtime_ns, path.read_text()) for path in kept} == before
    runs = {row[ID_COLUMN]: row[sweep_cli.RUN_COLUMN] for row in sweep_cli.read_results(second.results)}
    assert sorted(runs.values()) == [1, 1, 1, 1, 2, 2]
    assert {pid for pid, run in runs.items() if run == 2} == {path.stem for path in lost}
    ends = [entry for entry in sweep_cli.read_log(out) if entry["event"] == "end"]
    assert [entry["evaluated"] for entry in ends] == [6, 2]

    third = _run(raw, out)                     # nothing left: no cluster, same rows
    assert (third.run, third.evaluated, third.skipped) == (3, 0, 6)


def test_interrupted_sweep_keeps_finished_points_and_a_rerun_completes_it(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT) of a real ``excavator sweep`` process: exit 130, finished rows kept; the rerun
    evaluates only the rest."""
    raw = {"mode": "grid", "parameters": {"duration": [DURATION * (1.0 + 0.1 * i) for i in range(8)],
                                          "profile": ["deep", "medium", "shallow"]}}   # full-rate paths
    spec_path = _write(tmp_path / "spec.yaml", raw)
    out = tmp_path / "sweep"
    command = [sys.executable, "-m", "excavator_ros.cli.main", "sweep", str(spec_path), "--out", str(out)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and process.poll() is None and len(list(out.glob("points/*.json"))) < 2:
        time.sleep(0.1)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120.0)
    kept = {path.stem for path in out.glob("points/*.json")}
    assert process.returncode == 130, stderr[-2000:]
    assert 2 <= len(kept) < 24
    assert not list(out.glob("points/.*.partial"))
    end = [entry for entry in sweep_cli.read_log(out) if entry["event"] == "end"]
    assert end == [{**end[0], "complete": False, "evaluated": len(kept)}]

    rerun = subprocess.run(command, capture_output=True, text=True, timeout=300.0)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    rows = sweep_cli.read_results(out / "results.parquet")
    assert len(rows) == 24 and not any(row[ERROR_COLUMN] for row in rows)
    assert {row[ID_COLUMN] for row in rows if row[sweep_cli.RUN_COLUMN] == 1} == kept
    assert sweep_cli.read_log(out)[-1]["evaluated"] == 24 - len(kept)


# ----------------------------------------------------------------------------------------------- CLI
def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    sweep_cli.add_parser(parser.add_subparsers())
    args = parser.parse_args(["sweep", *argv])
    return args.run(args)


def _write(path: Path, data: object) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("spec, argv_extra, input_name", [
    ({"mode": "grid", "parameters": {"links.boom.weight": [1.0]}}, [], "SPEC"),
    ("mode: [grid", [], "SPEC"),
    (_grid({"duration": [5.0]}), ["--workers", "0"], "--workers"),
    (_grid({"duration": [5.0]}), ["--config", "/nonexistent/excavator.yaml"], "--config"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, spec: object, argv_extra: list[str],
                                                      input_name: str) -> None:
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(spec) if isinstance(spec, str) else _write(spec_path, spec)
    out = tmp_path / "out"
    with pytest.raises(CliError) as error:
        _cli([str(spec_path), "--out", str(out), *argv_extra])
    assert error.value.input_name == input_name
    assert "\n" not in str(error.value)
    assert not out.exists()


def test_cli_refuses_a_folder_of_another_sweep(tmp_path: Path) -> None:
    out = tmp_path / "out"
    spec = parse_spec(_grid({"duration": [DURATION]}), KEYS)
    sweep_cli.prepare_out_dir(out, sweep_cli.sweep_record(spec, default_config_path()))
    record = (out / sweep_cli.RECORD_FILE).read_text()
    other = _write(tmp_path / "other.yaml", _grid({"duration": [1.2 * DURATION]}))
    with pytest.raises(CliError) as error:
        _cli([str(other), "--out", str(out)])
    assert error.value.input_name == "--out" and "another spec" in str(error.value)
    assert (out / sweep_cli.RECORD_FILE).read_text() == record
    assert json.loads(record)["spec"]["parameters"] == {"duration": [DURATION]}
