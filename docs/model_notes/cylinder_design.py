"""Design check of the cylinder mounts, strokes and joint limits in config/excavator.yaml.

Run:  .venv/bin/python docs/model_notes/cylinder_design.py [key=value ...]   (config overrides, YAML values)

It prints, for the digging workspace (the deep, medium and shallow paths of config.digging under the
muck-pile face), each cylinder's stroke use and smallest moment arm |dc_i/dtheta_i|, then the joint
range each stroke allows and whether the joint limits enclose it, and whether a dead centre (a sign change
of dc_i/dtheta_i) lies anywhere inside the joint limits within the strokes. The design rules are those of
docs/model_notes/kinematics.md ("Chosen numbers"); the script exits non-zero if one is broken.
"""
from __future__ import annotations

import sys

import numpy as np
import yaml

from excavator_ros.model import cylinders, kinematics
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import MAX_STROKE_RATIO, load_config
from excavator_ros.model.trajectories import paper_path

STROKE_MARGIN = 0.05      # each cylinder stays >= 5 % of its stroke away from both ends while digging
MIN_MOMENT_ARM_M = 0.4    # |dc_i/dtheta_i| >= 0.4 m while digging (no dead centre)
PATH_RATE_HZ = 20.0       # samples per second of the design paths (the check is geometric)
GRID = 400                # samples per joint for the joint-box scans


def workspace(arm: Arm) -> np.ndarray:
    """Joint angles along the three paper paths, (N, 3)."""
    paths = [paper_path(arm.cfg, name, rate_hz=PATH_RATE_HZ) for name in arm.cfg.digging.profiles]
    return np.concatenate([kinematics.inverse(arm, p.xz, p.phi) for p in paths])


def stroke_range_of_joints(arm: Arm) -> list:
    """Per joint: (lowest, highest) angle reachable inside the strokes on the design branch, scanning a
    window of +-1 rad around the joint limits (the earlier joints held inside their limits)."""
    low, high = cylinders.stroke_limits(arm)
    sense = cylinders.senses(arm)
    q_grid = [np.linspace(lo - 1.0, hi + 1.0, GRID) for lo, hi in zip(arm.joint_lower, arm.joint_upper)]
    inside = [np.linspace(lo, hi, GRID // 8) for lo, hi in zip(arm.joint_lower, arm.joint_upper)]
    out = []
    for i in range(3):
        axes = [inside[j] for j in range(i)] + [q_grid[i]] + [np.zeros(1)] * (2 - i)
        q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        c = cylinders.lengths(arm, q)[:, i]
        branch = np.sign(cylinders.jacobian(arm, q)[:, i, i]) == sense[i]
        ok = (c >= low[i]) & (c <= high[i]) & branch
        out.append((q[ok, i].min(), q[ok, i].max()) if ok.any() else (np.nan, np.nan))
    return out


def dead_centre_inside_limits(arm: Arm) -> list:
    """Per cylinder: smallest |dc_i/dtheta_i| and whether its sign flips over the joint box within the strokes."""
    low, high = cylinders.stroke_limits(arm)
    axes = [np.linspace(lo, hi, 60) for lo, hi in zip(arm.joint_lower, arm.joint_upper)]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    c = cylinders.lengths(arm, q)
    arms = np.diagonal(cylinders.jacobian(arm, q), axis1=-2, axis2=-1)
    sense = cylinders.senses(arm)
    out = []
    for i in range(3):
        ok = (c[:, i] >= low[i]) & (c[:, i] <= high[i])
        out.append((np.abs(arms[ok, i]).min(), bool(np.any(np.sign(arms[ok, i]) != sense[i]))))
    return out


def main(argv: list) -> int:
    overrides = {k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in argv)}
    arm = Arm.from_config(load_config(overrides=overrides or None))
    q = workspace(arm)
    c = cylinders.lengths(arm, q)
    frac = cylinders.stroke_fraction(arm, c)
    moment = np.abs(np.diagonal(cylinders.jacobian(arm, q), axis1=-2, axis2=-1))
    low, high = cylinders.stroke_limits(arm)
    failures = []
    print(f"workspace: {len(q)} samples; joint ranges while digging:")
    for j, name in enumerate(arm.joint_names):
        print(f"  {name:13s} [{q[:, j].min():+.3f}, {q[:, j].max():+.3f}] rad")
    print("cylinder         stroke [m]       ratio  used while digging   min |dc/dtheta|")
    for i, name in enumerate(arm.cylinder_names):
        ratio = high[i] / low[i]
        print(f"  {name:15s} [{low[i]:.2f}, {high[i]:.2f}]  {ratio:.2f}   [{frac[:, i].min():.3f}, "
              f"{frac[:, i].max():.3f}]       {moment[:, i].min():.3f} m")
        if frac[:, i].min() < STROKE_MARGIN or frac[:, i].max() > 1.0 - STROKE_MARGIN:
            failures.append(f"{name}: stroke margin < {STROKE_MARGIN:.0%} while digging")
        if moment[:, i].min() < MIN_MOMENT_ARM_M:
            failures.append(f"{name}: moment arm < {MIN_MOMENT_ARM_M} m while digging")
        if ratio > MAX_STROKE_RATIO:
            failures.append(f"{name}: extended/retracted > {MAX_STROKE_RATIO}")
    print("joint          limits [rad]        allowed by the stroke [rad]")
    for j, (name, (lo, hi)) in enumerate(zip(arm.joint_names, stroke_range_of_joints(arm))):
        print(f"  {name:13s} [{arm.joint_lower[j]:+.3f}, {arm.joint_upper[j]:+.3f}]   [{lo:+.3f}, {hi:+.3f}]")
        if not (arm.joint_lower[j] <= lo and hi <= arm.joint_upper[j]):
            failures.append(f"{name}: limits do not enclose the stroke range")
    for name, (smallest, flips) in zip(arm.cylinder_names, dead_centre_inside_limits(arm)):
        print(f"  {name:15s} inside limits and strokes: min |dc/dtheta| = {smallest:.3f} m, dead centre: {flips}")
        if flips:
            failures.append(f"{name}: dead centre inside the joint limits")
    for failure in failures:
        print("FAIL", failure)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
