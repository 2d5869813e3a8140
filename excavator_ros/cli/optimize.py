"""``excavator optimize --objective {energy,peak_power} --out DIR [--duration S]`` (issue 8).

Searches the digging path that minimises the total energy or the peak total power (eqs. (5)-(6)) for a
full bucket in the given time, with :func:`excavator_ros.model.optimize.optimize_path` (parametrisation:
docs/studies.md), and writes into the new folder DIR::

    optimal_path.csv   the optimum as a path file: ``excavator dig --path DIR/optimal_path.csv``
    optimize.json      parameters, objective, the paper paths' metrics and the improvement over each
    report.md          the comparison table and the figures below
    paths.png          the four tip paths against the muck pile
    power.png          total power against time for the four paths
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from excavator_ros.cli.dig import add_config_argument, load_cli_arm, positive_number
from excavator_ros.cli.errors import CliError, make_new_dir, reading_input, require_new_dir
from excavator_ros.model.optimize import OBJECTIVES, Evaluation, OptimisationResult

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


def plot_paths(cfg, result: OptimisationResult, path: Path) -> None:
    """The tip paths against the 50 deg muck pile (face from the toe to the bench top, then the bench)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from excavator_ros.model import trajectories

    whole_face = trajectories.face_length(cfg)
    toe = np.asarray(cfg.muck_pile.toe_xz_m)
    top = trajectories.face_to_xz(cfg, whole_face, 0.0)
    back = top + np.array([whole_face, 0.0])
    pile = np.array([toe, top, back, [back[0], toe[1]]])
    figure, axis = plt.subplots(figsize=(7.0, 5.0))
    axis.fill(pile[:, 0], pile[:, 1], color="tan", alpha=0.5, label="muck pile")
    for name, evaluation in _runs(result):
        tip = evaluation.result.to_series().tip_xz
        axis.plot(tip[:, 0], tip[:, 1], lw=2.5 if name == "optimised" else 1.2, label=name)
    axis.set_aspect("equal")
    axis.set_xlabel("x (m)")
    axis.set_ylabel("z (m)")
    axis.set_title(f"tip paths, full bucket in {result.duration:g} s")
    axis.legend()
    axis.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_power(result: OptimisationResult, path: Path) -> None:
    """Total cylinder power (eq. 6) against time for the paper paths and the optimum."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7.0, 4.0))
    for name, evaluation in _runs(result):
        series = evaluation.result.to_series()
        axis.plot(series.t, series.total_power, lw=2.5 if name == "optimised" else 1.2, label=name)
    axis.set_xlabel("t (s)")
    axis.set_ylabel("total power (W)")
    axis.set_title(f"power, objective: {result.objective}")
    axis.legend()
    axis.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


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


def run(args: argparse.Namespace) -> int:
    """The ``excavator optimize`` handler: validate the inputs, search, write DIR."""
    from tqdm import tqdm

    from excavator_ros.model.optimize import optimize_path
    from excavator_ros.model.trajectories import save_path_file

    if args.max_evaluations < 1:
        raise CliError("--max-evaluations", args.max_evaluations, "must be an integer >= 1")
    out = require_new_dir("--out", args.out)
    arm = load_cli_arm(args.config)

    with tqdm(total=args.max_evaluations, desc=f"optimize {args.objective}", unit="run") as bar:
        with reading_input("--duration", args.duration):
            result = optimize_path(arm, args.objective, args.duration, args.rate_hz, args.max_evaluations,
                                   callback=lambda evaluation: bar.update())
    make_new_dir("--out", out)
    save_path_file(out / PATH_FILE, result.optimum.path)
    record = result_record(result)
    (out / "optimize.json").write_text(json.dumps(record, indent=2) + "\n")
    plot_paths(arm.cfg, result, out / "paths.png")
    plot_power(result, out / "power.png")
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
