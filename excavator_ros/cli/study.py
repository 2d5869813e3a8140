"""``excavator study --out DIR``: the paper's two studies of section 3.1 through the ROS node graph.

1. Digging time (Figure 10): the standard path (config ``digging.standard_profile``) in each of
   ``digging.study_durations_s`` (5, 7.5, 10 s).
2. Digging path (Figures 11, 12): the deep, medium and shallow paths in ``digging.standard_duration_s``
   (7.5 s), each filling the bucket.

The standard run (medium, 7.5 s) belongs to both, so five digs run, each exactly as ``excavator dig`` runs
it (its own isolated ROS domain, the simulator at real_time_factor 0, a bag and a report per run). DIR::

    runs/<profile>_<duration>s/bag, .../report     every dig (excavator dig layout)
    fig07_tip_path.png ... fig12_power_paths.png     the paper's figures from the recorded bags
    study.json     analysis.study_summary: the run summaries, peak_power_ratio_5s_over_10s,
                   peak_power_ratio_shallow_over_deep, energy by duration
    report.md      the figures and a table of the paper's claims (analysis.paper_claims): each statement
                   beside the value measured, whether it holds, and why
"""
from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from excavator_ros.cli import dig, report
from excavator_ros.cli.errors import make_new_dir, require_new_dir
from excavator_ros.model import analysis
from excavator_ros.model.analysis import RunSeries
from excavator_ros.model.arm import Arm
from excavator_ros.model.trajectories import PROFILES

STUDY_FILE = "study.json"
REPORT_FILE = "report.md"
RUNS_DIR = "runs"
STUDY_FIGURES = {
    "tip_path": "fig07_tip_path.png",
    "joint_angles": "fig08_joint_angles.png",
    "cylinder_forces": "fig09_cylinder_forces.png",
    "power_durations": "fig10_power_durations.png",
    "paths": "fig11_paths.png",
    "power_paths": "fig12_power_paths.png",
}


def study_runs(cfg) -> list[tuple[str, float]]:
    """(profile, duration) of every dig of the two studies, the shared standard run once."""
    digging = cfg.digging
    runs = [(digging.standard_profile, float(d)) for d in digging.study_durations_s]
    runs += [(p, float(digging.standard_duration_s)) for p in PROFILES
             if (p, float(digging.standard_duration_s)) not in runs]
    return runs


def run_name(profile: str, duration: float) -> str:
    return f"{profile}_{duration:g}s"


def _label(series: RunSeries) -> str:
    return f"{series.profile}, {series.duration_s:g} s"


def write_figures(arm: Arm, series: dict[tuple[str, float], RunSeries], out: Path) -> dict[str, Path]:
    """Figures 7-12 of the paper from the study's runs."""
    digging = arm.cfg.digging
    standard = series[(digging.standard_profile, float(digging.standard_duration_s))]
    by_duration = [series[(digging.standard_profile, float(d))] for d in sorted(digging.study_durations_s)]
    by_path = [series[(p, float(digging.standard_duration_s))] for p in PROFILES]
    paths = {key: out / name for key, name in STUDY_FIGURES.items()}
    report.plot_tip_paths(arm.cfg, [(_label(standard), standard)], paths["tip_path"],
                          "Figure 7: bucket tip path of the standard dig")
    report.plot_joint_angles(standard, paths["joint_angles"])
    report.plot_cylinder_forces(standard, paths["cylinder_forces"])
    report.plot_power([(f"{s.duration_s:g} s", s) for s in by_duration], paths["power_durations"],
                      f"Figure 10: total power, {digging.standard_profile} path in "
                      f"{', '.join(f'{s.duration_s:g}' for s in by_duration)} s")
    report.plot_tip_paths(arm.cfg, [(s.profile, s) for s in by_path], paths["paths"],
                          f"Figure 11: the three paths (full bucket, {digging.standard_duration_s:g} s)")
    report.plot_power([(s.profile, s) for s in by_path], paths["power_paths"],
                      f"Figure 12: total power of the three paths in {digging.standard_duration_s:g} s")
    return paths


def _cell(value: Any) -> str:
    """A table cell: numbers rounded, mappings as ``key: value`` lists, no pipes."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_cell(v)}" for k, v in value.items())
    return str(value).replace("|", "/")


def markdown_report(study: dict[str, Any], claims: Sequence[dict[str, Any]], figures: dict[str, Path],
                    out: Path) -> str:
    """report.md: runs table, figures, and the claims table (claim, paper, measured, holds, why)."""
    lines = ["# Section 3.1 studies through the ROS node graph", "",
             "Each run is a dig of `excavator dig` (its bag and report under `runs/`). Power is eq. (5) "
             "`|F ċ|` per cylinder, summed as eq. (6); energy is its time integral.", "",
             "## Runs", "",
             "| run | samples | cut volume (m³) | max tip error (m) | peak total power (kW) | energy (kJ) |",
             "|---|---|---|---|---|---|"]
    for run in study["runs"]:
        error = run["max_tip_error_m"]
        lines.append(f"| {run['profile']}, {run['duration_s']:g} s | {run['samples']} | "
                     f"{run['cut_volume_m3']:.3f} | {'n/a' if error is None else f'{error:.2e}'} | "
                     f"{run['peak_power_W']['total'] / 1e3:.1f} | {run['energy_J']['total'] / 1e3:.1f} |")
    lines += ["", f"Peak power ratio {study['study_durations_s'][0]:g} s / {study['study_durations_s'][-1]:g} s: "
              f"**{study['peak_power_ratio_5s_over_10s']:.3f}**; shallow / deep: "
              f"**{study['peak_power_ratio_shallow_over_deep']:.3f}**.", "",
              "## The paper's claims", "", "| claim | paper | measured | holds | why |", "|---|---|---|---|---|"]
    for claim in claims:
        lines.append("| " + " | ".join(_cell(claim[k]) for k in ("claim", "paper", "measured", "holds", "why")) + " |")
    lines += ["", "## Figures", ""]
    for key, path in figures.items():
        lines += [f"![{key}]({path.relative_to(out).as_posix()})", ""]
    return "\n".join(lines)


def run_study(arm: Arm, out: Path, options: dig.GraphOptions) -> dict[str, Any]:
    """Every dig of the study through the graph, then figures, study.json and report.md in ``out``."""
    runs = study_runs(arm.cfg)
    make_new_dir("--out", out)
    (out / RUNS_DIR).mkdir()
    series: dict[tuple[str, float], RunSeries] = {}
    summaries = []
    for k, (profile, duration) in enumerate(runs, start=1):
        print(f"[{k}/{len(runs)}] dig {profile} in {duration:g} s ...", flush=True)
        request = dig.DigRequest(profile=profile, duration_s=duration, condition="mixed", path_file=None)
        model = dig.check_dig(arm, request)
        result = dig.dig_through_graph(arm, request, model, out / RUNS_DIR / run_name(profile, duration), options)
        series[(profile, duration)] = result.series
        summaries.append(result.summary)
        print(f"[{k}/{len(runs)}] done: peak power {result.summary['peak_power_W']['total'] / 1e3:.1f} kW, "
              f"energy {result.summary['energy_J']['total'] / 1e3:.1f} kJ", flush=True)
    study = analysis.study_summary(summaries, arm.cfg)
    claims = analysis.paper_claims(study)
    (out / STUDY_FILE).write_text(json.dumps({**study, "claims": claims}, indent=2) + "\n", encoding="utf-8")
    figures = write_figures(arm, series, out)
    (out / REPORT_FILE).write_text(markdown_report(study, claims, figures, out) + "\n", encoding="utf-8")
    return study


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``excavator study``."""
    parser = sub.add_parser("study", help="the paper's two studies (Figures 7-12) through the node graph",
                            description=__doc__.split("\n\n")[0] + " Five digs; progress on stdout.")
    parser.add_argument("--out", required=True, metavar="DIR", help="study folder to create (must not exist)")
    dig.add_graph_arguments(parser)
    dig.add_config_argument(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """``excavator study --out DIR``."""
    out = require_new_dir("--out", args.out)
    arm = dig.load_cli_arm(args.config)
    options = dig.graph_options(args)
    study = run_study(arm, out, options)
    print(f"report: {out / REPORT_FILE} (peak power 5 s / 10 s = {study['peak_power_ratio_5s_over_10s']:.3f}, "
          f"shallow / deep = {study['peak_power_ratio_shallow_over_deep']:.3f})")
    return 0
