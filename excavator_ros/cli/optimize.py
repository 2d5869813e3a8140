"""``excavator optimize --objective {energy,peak_power} --out DIR [--duration S]`` (issue 8).

Searches the digging path that minimises the total energy or the peak total power (eqs. (5)-(6)) for a
full bucket in the given time, with :func:`excavator_ros.model.optimize.optimize_path` (parametrisation:
docs/studies.md), and writes into the new folder DIR::

    optimal_path.csv   the optimum as a path file: ``excavator dig --path DIR/optimal_path.csv``
    optimize.json      parameters, objective, the paper paths' metrics and the improvement over each
    report.md          the comparison table and the figures below
    paths.png          the tip paths against the muck pile (paper paths that are feasible, and the optimum)
    power.png          total power against time for the same paths
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from excavator_ros.cli import report
from excavator_ros.cli.dig import add_config_argument, load_cli_arm, positive_number
from excavator_ros.cli.errors import CliError, make_new_dir, reading_input, require_new_dir
from excavator_ros.model import trajectories
from excavator_ros.model.optimize import OBJECTIVES, Evaluation, OptimisationResult, optimize_path

PATH_FILE = "optimal_path.csv"
DEFAULT_MAX_EVALUATIONS = 200


def _metrics(evaluation: Evaluation) -> dict[str, Any]:
    summary = evaluation.result.summary()
    return {"energy_J": summary["energy_J"]["total"], "peak_power_W": summary["peak_power_W"]["total"],
            "cut_volume_m3": summary["cut_volume_m3"], "objective": evaluation.value}


def result_record(result: OptimisationResult) -> dict[str, Any]:
    """optimize.json: what was minimised, the optimum, the paper paths and the improvement over each."""
    return {
        "objective": result.objective,
        "objective_key": OBJECTIVES[result.objective],
        "duration_s": result.duration,
        "evaluations": result.evaluations,
        "optimizer_message": result.message,
        "start_profile": result.start_profile,
        "optimum": {"parameters": result.optimum.shape.as_dict(), **_metrics(result.optimum)},
        "paper_paths": {name: ({"parameters": e.shape.as_dict(), **_metrics(e)} if e.value is not None
                               else {"parameters": e.shape.as_dict(), "infeasible": e.reason})
                        for name, e in result.paper.items()},
        "improvement": result.improvement(),
        "path_file": PATH_FILE,
    }


def plot_figures(cfg, result: OptimisationResult, out: Path) -> None:
    """paths.png (the tip paths against the 50 deg muck pile) and power.png (total power, eq. 6, against
    time) of the feasible paper paths and the optimum: the report's figures (cli/report.py)."""
    runs = [(name, evaluation.result.to_series()) for name, evaluation in _runs(result)]
    report.plot_tip_paths(cfg, runs, out / "paths.png", f"tip paths, full bucket in {result.duration:g} s")
    report.plot_power(runs, out / "power.png", f"total power, objective: {result.objective}")


def _runs(result: OptimisationResult) -> list[tuple[str, Evaluation]]:
    feasible = [(name, e) for name, e in result.paper.items() if e.value is not None]
    return [*feasible, ("optimised", result.optimum)]


def report_text(record: dict[str, Any]) -> str:
    """report.md: the comparison table (SI units) and the figures."""
    lines = [f"# Optimal digging path: minimum {record['objective']} ({record['objective_key']})", "",
             f"Full bucket, end time {record['duration_s']:g} s; bounded Nelder-Mead from the "
             f"{record['start_profile']} path, {record['evaluations']} candidate runs ({record['optimizer_message']}).",
             "Parametrisation: docs/studies.md.", "",
             "| path | face length (m) | pitch start..end (rad) | energy (J) | peak power (W) | cut volume (m^3) "
             "| improvement |",
             "|---|---|---|---|---|---|---|"]
    rows = {**record["paper_paths"], "optimised": record["optimum"]}
    for name, row in rows.items():
        p = row["parameters"]
        pitch = f"{p['pitch_start_rad']:.3f}..{p['pitch_end_rad']:.3f}"
        if "infeasible" in row:
            lines.append(f"| {name} | {p['face_length_m']:.3f} | {pitch} | infeasible: {row['infeasible']} | | | |")
            continue
        gain = record["improvement"].get(name)
        gain_text = "" if name == "optimised" else f"{100.0 * gain:.1f} %"
        lines.append(f"| {name} | {p['face_length_m']:.3f} | {pitch} | {row['energy_J']:.4g} | "
                     f"{row['peak_power_W']:.4g} | {row['cut_volume_m3']:.3f} | {gain_text} |")
    shape = ", ".join(f"{a:.3f}" for a in record["optimum"]["parameters"]["legendre_coefficients"])
    lines += ["", f"Optimum depth modulation (Legendre a_1..a_K): {shape}.", "",
              "Improvement = 1 - optimum / path, on the objective.", "",
              "![tip paths against the muck pile](paths.png)", "", "![total power against time](power.png)", "",
              f"The optimum as a path file: `{record['path_file']}` "
              f"(`excavator dig --path {record['path_file']}`).", ""]
    return "\n".join(lines)


def check_sampling(cfg, duration: float | None, rate_hz: float | None) -> None:
    """``--duration`` and ``--rate-hz`` within the config's limits (trajectories.sample_times), checked
    before the search starts: one line naming the option."""
    if duration is not None:
        with reading_input("--duration", duration):
            trajectories.check_duration(cfg, duration)
    if rate_hz is not None:
        with reading_input("--rate-hz", rate_hz):
            trajectories.sample_times(cfg, 0.0, cfg.digging.standard_duration_s if duration is None else duration,
                                      rate_hz)


def run(args: argparse.Namespace) -> int:
    """The ``excavator optimize`` handler: validate the inputs, search, write DIR."""
    from tqdm import tqdm

    if args.max_evaluations < 1:
        raise CliError("--max-evaluations", args.max_evaluations, "must be an integer >= 1")
    out = require_new_dir("--out", args.out)
    arm = load_cli_arm(args.config)
    check_sampling(arm.cfg, args.duration, args.rate_hz)

    with tqdm(total=args.max_evaluations, desc=f"optimize {args.objective}", unit="run") as bar:
        with reading_input("--duration", args.duration):
            result = optimize_path(arm, args.objective, args.duration, args.rate_hz, args.max_evaluations,
                                   callback=lambda evaluation: bar.update())
    make_new_dir("--out", out)
    trajectories.save_path_file(out / PATH_FILE, result.optimum.path)
    record = result_record(result)
    (out / "optimize.json").write_text(json.dumps(record, indent=2) + "\n")
    plot_figures(arm.cfg, result, out)
    (out / "report.md").write_text(report_text(record))
    gains = ", ".join(f"{name} {100.0 * gain:.1f} %" for name, gain in record["improvement"].items())
    print(f"optimum {OBJECTIVES[args.objective]} = {result.optimum.value:.6g} after {result.evaluations} runs; "
          f"improvement over {gains}; wrote {out / 'report.md'}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``excavator optimize`` on the subcommand parsers of ``excavator``."""
    parser = sub.add_parser("optimize", help="energy- or peak-power-optimal digging path (docs/studies.md)",
                            description=__doc__.split("\n\n")[1])
    parser.add_argument("--objective", required=True, choices=tuple(OBJECTIVES), help="what to minimise")
    parser.add_argument("--out", required=True, metavar="DIR", help="new output folder")
    parser.add_argument("--duration", type=positive_number("s"), default=None, metavar="S",
                        help="end time of the dig (default digging.standard_duration_s)")
    parser.add_argument("--max-evaluations", type=int, default=DEFAULT_MAX_EVALUATIONS, metavar="N",
                        help=f"candidate runs of the search (default {DEFAULT_MAX_EVALUATIONS})")
    parser.add_argument("--rate-hz", type=positive_number("Hz"), default=None, metavar="HZ",
                        help="path sample rate of every run (default digging.sample_rate_hz)")
    add_config_argument(parser)
    parser.set_defaults(run=run)


#: The name the issue uses for the registration hook.
register = add_parser
