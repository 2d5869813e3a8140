"""Energy- and peak-power-optimal digging paths (issue 8): parametrisation invariants, feasibility, the
optimiser against the paper's three paths, and the CLI's outputs."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from excavator_ros.cli import optimize as optimize_cli
from excavator_ros.cli.errors import CliError
from excavator_ros.model import trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import load_config
from excavator_ros.model.optimize import (
    OBJECTIVES,
    PathShape,
    evaluate,
    objective_value,
    optimize_path,
    search_bounds,
    shaped_path,
)
from excavator_ros.model.pipeline import run_dig
from excavator_ros.model.sweep import flatten

CFG = load_config()
ARM = Arm.from_config(CFG)
DURATION = CFG.digging.standard_duration_s
#: A coarse path keeps the search quick (every path of a comparison uses the same rate).
RATE_HZ = CFG.digging.sample_rate_hz / 10.0
BUDGET = 40
CAPACITY = CFG.bucket.capacity_m3
MEDIUM = PathShape.from_profile(CFG, "medium")


@pytest.mark.parametrize("profile", trajectories.PROFILES)
def test_zero_modulation_is_the_paper_path(profile: str) -> None:
    """Second formulation: elliptic-integral timing (trajectories) vs quadrature + spline inversion (here)."""
    ours = shaped_path(CFG, PathShape.from_profile(CFG, profile), DURATION)
    paper = trajectories.paper_path(CFG, profile, DURATION)
    np.testing.assert_array_equal(ours.t, paper.t)
    np.testing.assert_allclose(ours.xz, paper.xz, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(ours.phi, paper.phi, rtol=0.0, atol=1e-12)


def _random_shapes(count: int, seed: int) -> list[PathShape]:
    rng = np.random.default_rng(seed)
    whole = trajectories.face_length(CFG)
    return [PathShape(float(rng.uniform(0.4 * whole, 0.8 * whole)), tuple(rng.uniform(-0.5, 0.5, 2).tolist()),
                      float(rng.uniform(-0.4, 0.0)), float(rng.uniform(0.4, 0.8))) for _ in range(count)]


@pytest.mark.parametrize("shape", _random_shapes(6, seed=8))
def test_every_candidate_fills_the_bucket_at_constant_speed_and_ends_on_time(shape: PathShape) -> None:
    path = shaped_path(CFG, shape, DURATION)
    # Cut volume by the pile's own rule (trapezoid of the sampled depth), not the quadrature that set D.
    volume = trajectories.cut_area(CFG, path.xz)[-1] * CFG.bucket.width_m
    assert volume == pytest.approx(CAPACITY, rel=1e-5)
    s, d = trajectories.xz_to_face(CFG, path.xz[[0, -1]])
    np.testing.assert_allclose(s, [0.0, shape.face_length_m], atol=1e-9)     # enters at the toe ...
    np.testing.assert_allclose(d, 0.0, atol=1e-9)                             # ... and leaves on the face
    step = np.linalg.norm(np.diff(path.xz, axis=0), axis=1)
    assert np.ptp(step) < 1e-4 * step.mean()                                  # constant tip speed
    assert path.t[-1] == DURATION and path.t[0] == 0.0
    np.testing.assert_allclose(np.diff(path.phi), np.diff(path.phi).mean(), rtol=1e-9)   # pitch linear in t


def test_a_path_leaving_the_pile_or_the_reach_is_infeasible() -> None:
    low, high = search_bounds(CFG)[1]
    off_pile = evaluate(ARM, PathShape(MEDIUM.face_length_m, (low, 0.0), MEDIUM.pitch_start_rad,
                                       MEDIUM.pitch_end_rad), "energy", DURATION, RATE_HZ)
    assert off_pile.value is None and "cut volume" in off_pile.reason
    assert shaped_path(CFG, off_pile.shape, DURATION, RATE_HZ).xz[:, 1].min() < CFG.muck_pile.toe_xz_m[1]
    pitch_low = search_bounds(CFG)[-2][0]
    out_of_reach = evaluate(ARM, PathShape(MEDIUM.face_length_m, MEDIUM.shape, pitch_low, MEDIUM.pitch_end_rad),
                            "energy", DURATION, RATE_HZ)
    assert out_of_reach.value is None and out_of_reach.reason.startswith("ReachError")
    feasible = evaluate(ARM, MEDIUM, "energy", DURATION, RATE_HZ)
    assert feasible.value is not None and feasible.value > 0.0


@pytest.mark.parametrize("objective", tuple(OBJECTIVES))
def test_optimiser_beats_the_best_paper_path(objective: str) -> None:
    result = optimize_path(ARM, objective, DURATION, RATE_HZ, max_evaluations=BUDGET)
    best_paper = min(e.value for e in result.paper.values() if e.value is not None)
    assert result.optimum.value < best_paper
    assert result.evaluations <= BUDGET and len(result.history) == result.evaluations
    assert all(gain > 0.0 for gain in result.improvement().values()) and len(result.improvement()) == 3
    # Cross-check: the optimum path, run again on a fresh Arm, gives the reported objective, a full bucket
    # and the same end time as the paper's paths.
    again = run_dig(Arm.from_config(load_config()), duration=DURATION, path=result.optimum.path)
    assert objective_value(again, objective) == pytest.approx(result.optimum.value, rel=1e-12)
    summary = flatten(again.summary())
    assert summary["cut_volume_m3"] == pytest.approx(CAPACITY, rel=1e-2)
    assert again.t[-1] == DURATION


# ----------------------------------------------------------------------------------------------- CLI
def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    optimize_cli.add_parser(parser.add_subparsers())
    args = parser.parse_args(["optimize", *argv])
    return args.run(args)


def test_cli_writes_report_json_figures_and_a_path_file_that_runs(tmp_path: Path) -> None:
    out = tmp_path / "opt"
    assert _cli(["--objective", "energy", "--out", str(out), "--rate-hz", str(RATE_HZ),
                 "--max-evaluations", "12"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["optimal_path.csv", "optimize.json", "paths.png",
                                                      "power.png", "report.md"]
    record = json.loads((out / "optimize.json").read_text())
    assert set(record["paper_paths"]) == set(trajectories.PROFILES)
    path = trajectories.load_path_file(out / optimize_cli.PATH_FILE)
    result = run_dig(ARM, duration=DURATION, path=path)
    assert objective_value(result, "energy") == pytest.approx(record["optimum"]["objective"], rel=1e-12)
    for name, gain in record["improvement"].items():
        paper = record["paper_paths"][name]["objective"]
        assert gain == pytest.approx(1.0 - record["optimum"]["objective"] / paper, rel=1e-12)
    report = (out / "report.md").read_text()
    assert all(f"| {name} |" in report for name in (*trajectories.PROFILES, "optimised"))


@pytest.mark.parametrize("argv, input_name", [
    (["--max-evaluations", "0"], "--max-evaluations"),
    (["--config", "/nonexistent/excavator.yaml"], "--config"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, argv: list[str], input_name: str) -> None:
    out = tmp_path / "opt"
    with pytest.raises(CliError) as error:
        _cli(["--objective", "energy", "--out", str(out), *argv])
    assert error.value.input_name == input_name and "\n" not in str(error.value)
    assert not out.exists()


def test_cli_refuses_an_existing_folder(tmp_path: Path) -> None:
    out = tmp_path / "opt"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(CliError) as error:
        _cli(["--objective", "peak_power", "--out", str(out)])
    assert error.value.input_name == "--out"
    assert [p.name for p in out.iterdir()] == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"


def test_unknown_objective_is_refused() -> None:
    with pytest.raises(ValueError, match="objective 'work'"):
        optimize_path(ARM, "work", DURATION, RATE_HZ, max_evaluations=1)
