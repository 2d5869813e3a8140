"""``excavator report BAG --out DIR``: the report of one dig, from a recorded bag or from a RunSeries.

The report folder holds::

    summary.json       analysis.summarize (cut volume, tip error, peak force and when, peak power, energy)
    timeseries.csv     one row per state sample, SI column names with units (see timeseries_columns)
    tip_path.png       tip path against the 50 deg muck pile, commanded and achieved (Figure 7)
    joint_angles.png   boom/stick/bucket joint angles against time (Figure 8)
    cylinder_forces.png  boom/stick/bucket cylinder forces against time (Figure 9)
    power.png          cylinder power, eq. (5), and their sum, eq. (6), against time (Figure 10)
    dig.gif            the arm digging (links, cylinders, bucket) with the bucket_load and digging_force arrows

A bag from any ROS system with the topics of docs/architecture.md can be reported: it is read with rosbags
(``Stores.ROS2_KILTED``, :mod:`excavator_ros.io.bags`) into an :class:`analysis.RunSeries`, the same object
the offline pipeline produces, so one summary rule serves both.
"""
from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from excavator_ros.cli.errors import (  # noqa: E402
    CliError,
    add_config_argument,
    existing_dir,
    load_cli_arm,
    make_new_dir,
    one_line,
    require_new_dir,
    without_subject,
)
from excavator_ros.io import bags  # noqa: E402
from excavator_ros.io.topics import PIN_TOPICS, STATE_TOPICS, TOPICS  # noqa: E402
from excavator_ros.model import analysis, kinematics, trajectories  # noqa: E402
from excavator_ros.model.analysis import RunSeries  # noqa: E402
from excavator_ros.model.arm import Arm  # noqa: E402
from excavator_ros.model.config import CYLINDER_NAMES, JOINT_NAMES  # noqa: E402

SUMMARY_FILE = "summary.json"
TIMESERIES_FILE = "timeseries.csv"
FIGURES = {
    "tip_path": "tip_path.png",
    "joint_angles": "joint_angles.png",
    "cylinder_forces": "cylinder_forces.png",
    "power": "power.png",
    "animation": "dig.gif",
}
ANIMATION_FRAMES = 40
ANIMATION_FPS = 8
#: The longest arrow of each load in the animation, as a fraction of stick + bucket length.
ARROW_FRACTION = 0.3
DPI = 120
CYLINDER_COLOURS = {"boom_cylinder": "tab:blue", "stick_cylinder": "tab:orange", "bucket_cylinder": "tab:green"}
PILE_COLOUR = "#c8a97e"
WRENCH_AXES = ("fx_N", "fy_N", "fz_N", "mx_N_m", "my_N_m", "mz_N_m")


# --------------------------------------------------------------------------------------------------
# timeseries.csv and summary.json
# --------------------------------------------------------------------------------------------------

def timeseries_columns(series: RunSeries) -> dict[str, np.ndarray]:
    """Column name (with its SI unit) -> (N,) values, one row per state sample."""
    columns: dict[str, np.ndarray] = {"t_s": series.t}
    for i, joint in enumerate(JOINT_NAMES):
        columns[f"{joint}_position_rad"] = series.joint_position[:, i]
        columns[f"{joint}_velocity_rad_s"] = series.joint_velocity[:, i]
        columns[f"{joint}_torque_N_m"] = series.joint_effort[:, i]
    for i, cylinder in enumerate(CYLINDER_NAMES):
        columns[f"{cylinder}_length_m"] = series.cylinder_length[:, i]
        columns[f"{cylinder}_rate_m_s"] = series.cylinder_rate[:, i]
        columns[f"{cylinder}_force_N"] = series.cylinder_force[:, i]
        columns[f"{cylinder}_power_W"] = series.power[:, i]
    columns["total_power_W"] = series.total_power
    columns["tip_x_m"], columns["tip_z_m"] = series.tip_xz.T
    columns["bucket_pitch_rad"] = series.joint_position.sum(axis=1)
    columns["digging_force_x_N"], columns["digging_force_z_N"] = series.digging_force_xz.T
    columns["bucket_load_x_N"], columns["bucket_load_z_N"] = series.bucket_load_xz.T
    for pin, wrench in series.pin_force.items():
        axes = ("fx_N", "fz_N") if wrench.shape[1] == 2 else WRENCH_AXES
        for k, axis in enumerate(axes):
            columns[f"pin_{pin.lower()}_{axis}"] = wrench[:, k]
    return columns


def write_timeseries_csv(series: RunSeries, path: Path) -> None:
    """``timeseries.csv``: a header of column names, then one row per state sample."""
    columns = timeseries_columns(series)
    table = np.column_stack(list(columns.values()))
    np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt="%.10g")


def write_summary(summary: Mapping[str, Any], path: Path) -> None:
    """``summary.json``, indented, keys in the order analysis.summarize gives them."""
    path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------

def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def draw_muck_pile(ax: plt.Axes, cfg, x_max: float) -> None:
    """The muck pile of section 3.1: its 50 deg face from the toe up to the bench, and the bench top."""
    toe = np.asarray(cfg.muck_pile.toe_xz_m, dtype=float)
    crest = trajectories.face_to_xz(cfg, trajectories.face_length(cfg), 0.0)
    x_end = max(x_max, crest[0] + 1.0)
    outline = np.array([toe, crest, [x_end, crest[1]], [x_end, toe[1]]])
    ax.fill(outline[:, 0], outline[:, 1], color=PILE_COLOUR, alpha=0.5, zorder=0,
            label=f"muck pile ({math.degrees(cfg.muck_pile.face_angle_rad):.0f}° face)")
    ax.plot(outline[:2, 0], outline[:2, 1], color="saddlebrown", lw=1.5, zorder=1)
    ax.axhline(toe[1], color="0.4", lw=0.8, zorder=1)


def plot_tip_paths(cfg, runs: Sequence[tuple[str, RunSeries]], path: Path, title: str) -> Path:
    """Figures 7 and 11: achieved tip paths (solid) and commanded ones (dashed) against the muck pile."""
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    x_max = max(float(series.tip_xz[:, 0].max()) for _, series in runs) + 1.0
    draw_muck_pile(ax, cfg, x_max)
    for k, (label, series) in enumerate(runs):
        colour = f"C{k}"
        ax.plot(*series.tip_xz.T, color=colour, lw=2.5, alpha=0.7, label=f"{label}: achieved")
        if series.commanded_tip_xz is not None:
            ax.plot(*series.commanded_tip_xz.T, "--", color="k" if len(runs) == 1 else colour, lw=1.0,
                    label=f"{label}: commanded")
        ax.plot(*series.tip_xz[0], "o", color=colour, ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x, forward (m)")
    ax.set_ylabel("z, up (m)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_joint_angles(series: RunSeries, path: Path) -> Path:
    """Figure 8: the joint angles against time."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for i, joint in enumerate(JOINT_NAMES):
        ax.plot(series.t, np.degrees(series.joint_position[:, i]), label=joint)
    ax.plot(series.t, np.degrees(series.joint_position.sum(axis=1)), "k:", label="bucket pitch (sum)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint angle (deg)")
    ax.set_title(f"Joint angles ({series.profile}, {series.duration_s:g} s, {series.condition})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_cylinder_forces(series: RunSeries, path: Path) -> Path:
    """Figure 9: the cylinder forces against time (positive = pushing), their peaks marked."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for i, cylinder in enumerate(CYLINDER_NAMES):
        force_kn = series.cylinder_force[:, i] / 1e3
        peak = int(np.argmax(np.abs(force_kn)))
        ax.plot(series.t, force_kn, color=CYLINDER_COLOURS[cylinder], label=cylinder)
        ax.plot(series.t[peak], force_kn[peak], "v", color=CYLINDER_COLOURS[cylinder], ms=6)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cylinder force (kN, + pushing)")
    ax.set_title(f"Cylinder forces ({series.profile}, {series.duration_s:g} s, {series.condition}); ▼ peak |F|")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_power(runs: Sequence[tuple[str, RunSeries]], path: Path, title: str) -> Path:
    """Figures 10 and 12: total power, eq. (6), of each run against time; a single run also shows the
    power of each cylinder, eq. (5)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    if len(runs) == 1:
        series = runs[0][1]
        for i, cylinder in enumerate(CYLINDER_NAMES):
            ax.plot(series.t, series.power[:, i] / 1e3, color=CYLINDER_COLOURS[cylinder], lw=1.0, label=cylinder)
        ax.plot(series.t, series.total_power / 1e3, "k", lw=2.0, label="total")
    else:
        for k, (label, series) in enumerate(runs):
            ax.plot(series.t, series.total_power / 1e3, color=f"C{k}", lw=1.8,
                    label=f"{label} (peak {series.total_power.max() / 1e3:.0f} kW)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("power |F·ċ| (kW)")
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _frame_indices(n: int, frames: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(frames, n)).round().astype(int))


def _body_outlines(arm: Arm) -> dict[str, np.ndarray]:
    """Outline of each moving body in its own frame: the convex hull of its pins, its cylinder mounts
    and (bucket) its tip and payload centroid, (K, 2); the points in x order when they are collinear."""
    from scipy.spatial import ConvexHull

    points = {body: [np.zeros(2), np.array([length, 0.0])] for body, length in zip(arm.link_names, arm.lengths)}
    points["bucket"].append(np.asarray(arm.cfg.bucket.payload_centroid_xz_m, dtype=float))
    for spec in arm.cylinder_specs:
        for mount in (spec.from_, spec.to):
            if mount.body in points:
                points[mount.body].append(np.asarray(mount.xz_m, dtype=float))
    outlines = {}
    for body, pts in points.items():
        pts = np.array(pts)
        flat = np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-9) < 2
        outlines[body] = pts[np.argsort(pts[:, 0])] if flat else pts[ConvexHull(pts).vertices]
    return outlines


def _base_outline(arm: Arm) -> np.ndarray:
    """The upper structure in base_link: boom foot A, the base cylinder mounts, down to the ground."""
    top = [np.asarray(arm.boom_foot, dtype=float)] + [np.asarray(m.xz_m, dtype=float) for spec in arm.cylinder_specs
                                                    for m in (spec.from_, spec.to) if m.body == "base"]
    top = np.array(top)
    ground = arm.cfg.muck_pile.toe_xz_m[1]
    x_lo, x_hi = top[:, 0].min(), top[:, 0].max()
    return np.array([[x_lo, ground], *top[np.argsort(top[:, 0])], [x_hi, ground]])


def animate_dig(arm: Arm, series: RunSeries, path: Path, frames: int = ANIMATION_FRAMES) -> Path:
    """An animated GIF of the arm digging: boom, stick and bucket (outlines through their pins and cylinder
    mounts, kinematics.point_position), the three cylinders (cylinders.mount_points), the tip trace, and the
    bucket_load and digging_force arrows at the tip. Each arrow has its own scale (the load of eq. (4) can
    be hundreds of times smaller than the material's weight): its longest is 30 % of stick + bucket, and
    the legend gives the force it stands for."""
    from excavator_ros.model import cylinders

    index = _frame_indices(series.t.shape[0], frames)
    q = series.joint_position[index]
    tip = kinematics.tip_position(arm, q)                                            # (F, 2)
    mounts = cylinders.mount_points(arm, q)
    bodies = {body: kinematics.point_position(arm, q[:, None, :], body, local)     # (F, K, 2)
              for body, local in _body_outlines(arm).items()}
    loads = {"bucket_load": (series.bucket_load_xz[index], "tab:red"),
             "digging_force": (series.digging_force_xz[index], "tab:purple")}
    longest = {name: float(np.linalg.norm(f, axis=1).max()) for name, (f, _) in loads.items()}
    arrow_scale = {name: ARROW_FRACTION * float(np.sum(arm.lengths[1:])) / (peak or 1.0)
                   for name, peak in longest.items()}

    base = _base_outline(arm)
    everything = np.concatenate([base, tip, series.tip_xz, *(b.reshape(-1, 2) for b in bodies.values())])
    x_lo, z_lo = everything.min(axis=0) - 0.8
    x_hi, z_hi = everything.max(axis=0) + 0.8
    fig, ax = plt.subplots(figsize=(7.6, 4.4))
    draw_muck_pile(ax, arm.cfg, x_hi)
    ax.fill(base[:, 0], base[:, 1], color="0.7", zorder=1, label="upper structure")
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(z_lo, z_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x, forward (m)")
    ax.set_ylabel("z, up (m)")
    if series.commanded_tip_xz is not None:
        ax.plot(*series.commanded_tip_xz.T, "k--", lw=0.8, zorder=2, label="commanded tip path")
    (trace,) = ax.plot([], [], color="tab:blue", lw=1.5, zorder=2, label="achieved tip path")
    shapes = {body: ax.fill([], [], color=colour, ec="0.1", lw=1.0, zorder=3)[0]
              for body, colour in zip(bodies, ("0.35", "0.5", "0.25"))}
    pins = np.concatenate((kinematics.joint_origins(arm, q), tip[:, None, :]), axis=1)   # A, B, C, tip
    (links,) = ax.plot([], [], "-o", color="0.15", lw=4, ms=4, zorder=3, label="boom, stick, bucket")
    cylinder_lines = {name: ax.plot([], [], color=CYLINDER_COLOURS[name], lw=3, zorder=4,
                                    solid_capstyle="round", label=name)[0] for name in mounts}
    arrows = {name: ax.quiver([0.0], [0.0], [0.0], [0.0], color=colour, angles="xy", scale_units="xy",
                              scale=1.0, width=0.006, zorder=5,
                              label=f"{name} (longest = {longest[name] / 1e3:.3g} kN)")
              for name, (_, colour) in loads.items()}
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, borderaxespad=0.0)
    title = ax.set_title(" ")

    def draw(k: int) -> list:
        for body, shape in shapes.items():
            shape.set_xy(bodies[body][k])
        links.set_data(pins[k, :, 0], pins[k, :, 1])
        for name, (p_from, p_to) in mounts.items():
            cylinder_lines[name].set_data([p_from[k, 0], p_to[k, 0]], [p_from[k, 1], p_to[k, 1]])
        trace.set_data(series.tip_xz[: index[k] + 1, 0], series.tip_xz[: index[k] + 1, 1])
        for name, (force, _) in loads.items():
            arrows[name].set_offsets(tip[k])
            arrows[name].set_UVC(force[k, 0] * arrow_scale[name], force[k, 1] * arrow_scale[name])
        title.set_text(f"{series.profile} dig ({series.condition}), t = {series.t[index[k]]:.2f} s")
        return [trace, title, links, *shapes.values(), *cylinder_lines.values(), *arrows.values()]

    draw(0)
    fig.tight_layout()
    animation = FuncAnimation(fig, draw, frames=len(index), blit=False)
    animation.save(path, writer=PillowWriter(fps=ANIMATION_FPS), dpi=72)
    plt.close(fig)
    return path


def write_report(series: RunSeries, arm: Arm, out_dir: Path) -> dict[str, Any]:
    """Write the whole report of one run into the new folder ``out_dir``; return its summary."""
    make_new_dir("--out", out_dir)
    summary = analysis.summarize(series, arm.cfg)
    write_summary(summary, out_dir / SUMMARY_FILE)
    write_timeseries_csv(series, out_dir / TIMESERIES_FILE)
    label = f"{series.profile}, {series.duration_s:g} s"
    plot_tip_paths(arm.cfg, [(label, series)], out_dir / FIGURES["tip_path"],
                   f"Bucket tip path against the muck pile ({series.condition} condition)")
    plot_joint_angles(series, out_dir / FIGURES["joint_angles"])
    plot_cylinder_forces(series, out_dir / FIGURES["cylinder_forces"])
    plot_power([(label, series)], out_dir / FIGURES["power"],
               f"Cylinder power ({label}, {series.condition}); peak {series.total_power.max() / 1e3:.0f} kW")
    animate_dig(arm, series, out_dir / FIGURES["animation"])
    return summary


# --------------------------------------------------------------------------------------------------
# Bag -> RunSeries
# --------------------------------------------------------------------------------------------------

#: The contract's topics the report reads (relative names; a bag may hold them under a namespace), and
#: their types, from the topic table (excavator_ros.io.topics, importable without rclpy).
PATH_TOPIC = "bucket_tip_path"
FORCE_COMMAND_TOPIC = "force_command"
TOPIC_TYPES = {name: TOPICS[name].msgtype
               for name in (*STATE_TOPICS, *PIN_TOPICS.values(), PATH_TOPIC, FORCE_COMMAND_TOPIC)}


def _bag_topics(info: bags.BagInfo, wanted: Sequence[str]) -> dict[str, str]:
    """Relative contract name -> topic name in the bag (``/joint_states`` or ``/ns/joint_states``); one
    namespace only. Raises ValueError naming a missing required topic."""
    found: dict[str, str] = {}
    for name in wanted:
        matches = [topic for topic, count in info.counts.items()
                   if (topic == name or topic.endswith("/" + name)) and count > 0]
        namespaces = {topic[: -len(name)] for topic in matches}
        if len(namespaces) > 1:
            raise ValueError(f"topic {name}: found in several namespaces ({', '.join(sorted(matches))}); "
                             "report one run at a time")
        if matches:
            if info.types[matches[0]] != TOPIC_TYPES[name]:
                raise ValueError(f"topic {matches[0]}: type {info.types[matches[0]]}, expected {TOPIC_TYPES[name]}")
            found[name] = matches[0]
    missing = [name for name in (*STATE_TOPICS, *PIN_TOPICS.values()) if name in wanted and name not in found]
    if missing:
        raise ValueError(f"topic {missing[0]}: no messages (the report needs {', '.join(STATE_TOPICS)} "
                         f"and {', '.join(PIN_TOPICS.values())})")
    return found


def _rows_at(t: np.ndarray, common: np.ndarray) -> np.ndarray:
    """Index of each of the ``common`` stamps in the stamp array ``t`` of one topic."""
    return np.searchsorted(t, common)


def _ordered(series: bags.JointSeries, names: Sequence[str], topic: str) -> np.ndarray:
    """Column index of each of ``names`` in a JointState stream; ValueError naming a missing one."""
    missing = [name for name in names if name not in series.names]
    if missing:
        raise ValueError(f"topic {topic}: joint name {missing[0]!r} missing (has {', '.join(series.names)})")
    return np.array([series.names.index(name) for name in names])


def _custom_value(custom: Mapping[str, str], key: str) -> Any:
    text = custom.get(key)
    if text is None:
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _wrench_in_base(arm: Arm, q: np.ndarray, frame_ids: Sequence[str], force: np.ndarray,
                    torque: np.ndarray, topic: str) -> np.ndarray:
    """(N, 6) wrench [fx, fy, fz, mx, my, mz] in base_link axes, from a WrenchStamped stream whose
    frame_id is base_link or one of the link frames (rotated by kinematics.transforms)."""
    frames = set(frame_ids)
    if len(frames) != 1:
        raise ValueError(f"topic {topic}: header.frame_id changes between messages ({', '.join(sorted(frames))})")
    frame = frames.pop()
    if frame == "base_link":
        return np.hstack((force, torque))
    if frame not in arm.link_names:
        raise ValueError(f"topic {topic}: header.frame_id {frame!r}: expected base_link or one of "
                         f"{', '.join(arm.link_names)}")
    rotation = kinematics.transforms(arm, q)[:, arm.link_names.index(frame), :3, :3]
    return np.hstack((np.einsum("nij,nj->ni", rotation, force), np.einsum("nij,nj->ni", rotation, torque)))


def series_from_bag(bag_dir: Path, arm: Arm) -> RunSeries:
    """The RunSeries of a bag holding the contract's topics (rosbags, ROS 2 Kilted type store).

    State samples are matched across topics by header stamp (the simulator stamps every message of a
    sample with the same sim time), so a bag cut short mid-sample still reads. The run's profile,
    duration and condition come from the bag's custom_data (written by ``excavator dig``); a bag recorded
    elsewhere falls back to profile "custom", the commanded path's duration and condition "force" if a
    force_command was recorded, else "mixed".
    """
    info = bags.bag_info(bag_dir)
    topics = _bag_topics(info, tuple(TOPIC_TYPES))
    messages = bags.read_messages(bag_dir, [topics[name] for name in (*STATE_TOPICS, *PIN_TOPICS.values(),
                                                                      PATH_TOPIC) if name in topics])
    by_name = {name: messages[topic] for name, topic in topics.items() if topic in messages}
    joints = bags.joint_series(by_name["joint_states"])
    cyl = bags.joint_series(by_name["cylinder_states"])
    power = bags.joint_series(by_name["cylinder_power"])
    tip_t, tip_xyz, _ = bags.pose_series(by_name["bucket_tip"])
    wrenches = {name: bags.wrench_series(by_name[name]) for name in ("digging_force", "bucket_load",
                                                                      *PIN_TOPICS.values())}
    stamps = [joints.t, cyl.t, power.t, tip_t, *(w[0] for w in wrenches.values())]
    common = stamps[0]
    for t in stamps[1:]:
        common = np.intersect1d(common, t)
    if common.shape[0] < 2:
        raise ValueError(f"bag {bag_dir}: fewer than 2 state samples are on every state topic")

    j_rows, c_rows, p_rows = (_rows_at(s.t, common) for s in (joints, cyl, power))
    j_cols = _ordered(joints, JOINT_NAMES, "joint_states")
    c_cols = _ordered(cyl, CYLINDER_NAMES, "cylinder_states")
    p_cols = _ordered(power, CYLINDER_NAMES, "cylinder_power")
    q = joints.position[np.ix_(j_rows, j_cols)]

    def planar(name: str) -> np.ndarray:
        t, force, _ = wrenches[name]
        return force[_rows_at(t, common)][:, [0, 2]]

    pin_force = {}
    for pin, name in PIN_TOPICS.items():
        t, force, torque = wrenches[name]
        rows = _rows_at(t, common)
        frame_ids = [msg.header.frame_id for _, msg in by_name[name]]
        pin_force[pin] = _wrench_in_base(arm, q, [frame_ids[i] for i in rows], force[rows], torque[rows], name)

    commanded_t = commanded_xz = None
    if PATH_TOPIC in by_name:
        path_msg = by_name[PATH_TOPIC][-1][1]
        commanded_t = bags.stamps_s([(0, pose) for pose in path_msg.poses])
        commanded_xz = np.array([[p.pose.position.x, p.pose.position.z] for p in path_msg.poses], dtype=np.float64)

    custom = info.custom_data
    duration = _custom_value(custom, "duration_s")
    if duration is None:
        duration = float(commanded_t[-1] - commanded_t[0]) if commanded_t is not None else float(common[-1] - common[0])
    condition = _custom_value(custom, "condition") or ("force" if FORCE_COMMAND_TOPIC in topics else "mixed")
    return RunSeries(
        t=common,
        joint_position=q,
        joint_velocity=joints.velocity[np.ix_(j_rows, j_cols)],
        joint_effort=joints.effort[np.ix_(j_rows, j_cols)],
        cylinder_length=cyl.position[np.ix_(c_rows, c_cols)],
        cylinder_rate=cyl.velocity[np.ix_(c_rows, c_cols)],
        cylinder_force=cyl.effort[np.ix_(c_rows, c_cols)],
        power=power.effort[np.ix_(p_rows, p_cols)],
        tip_xz=tip_xyz[_rows_at(tip_t, common)][:, [0, 2]],
        commanded_t=commanded_t,
        commanded_tip_xz=commanded_xz,
        digging_force_xz=planar("digging_force"),
        bucket_load_xz=planar("bucket_load"),
        pin_force=pin_force,
        profile=str(_custom_value(custom, "profile") or "custom"),
        duration_s=float(duration),
        condition=str(condition),
    )


# --------------------------------------------------------------------------------------------------
# excavator report
# --------------------------------------------------------------------------------------------------

def read_bag_series(bag_dir: Path, arm: Arm) -> RunSeries:
    """:func:`series_from_bag`, its errors as one line naming the bag (bag-repair suggested when the
    folder holds a bag file that does not read)."""
    try:
        return series_from_bag(bag_dir, arm)
    except ValueError as exc:             # BagError, a missing topic, samples that do not fit a RunSeries
        problem = without_subject(one_line(exc), bag_dir)
        has_storage = any(bag_dir.glob("*.mcap")) or any(bag_dir.glob("*.db3"))
        if isinstance(exc, bags.BagError) and has_storage and "bag-repair" not in problem:
            problem += f" (if its recording was cut short, try `excavator bag-repair {bag_dir}`)"
        raise CliError("BAG", bag_dir, problem) from exc


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``excavator report``."""
    parser = sub.add_parser("report", help="the report (figures, summary.json, timeseries.csv) of a recorded bag",
                            description=__doc__.split("\n\n")[0] + "\n\nWrites DIR with: " +
                            ", ".join((SUMMARY_FILE, TIMESERIES_FILE, *FIGURES.values())) + ".")
    parser.add_argument("bag", metavar="BAG", help="rosbag2 folder with the topics of docs/architecture.md")
    parser.add_argument("--out", required=True, metavar="DIR", help="report folder to create (must not exist)")
    add_config_argument(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """``excavator report BAG --out DIR``."""
    out = require_new_dir("--out", args.out)
    bag = existing_dir("BAG", args.bag)
    arm = load_cli_arm(args.config)
    summary = write_report(read_bag_series(bag, arm), arm, out)
    print(f"report: {out} ({summary['samples']} samples, peak power {summary['peak_power_W']['total'] / 1e3:.1f} kW)")
    return 0
