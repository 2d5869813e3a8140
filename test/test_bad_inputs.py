"""Bad inputs (issue 7) without ROS: the model, the config, the URDF, path files and the ``excavator`` CLI.

Every case is one row of the catalogue in docs/reliability.md. Model functions must raise a ValueError
subclass (ReachError, PathError, ConfigError) whose message names the input, the index or key and what is
wrong; the CLI must exit non-zero with ONE ``excavator: error:`` line on stderr naming the input, print no
traceback, and leave every file that already existed byte-for-byte and mtime-for-mtime as it was.

Numbers come from the config and the model (reach l1 + l2, joint limits, strokes), never from this file.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from excavator_ros.cli.main import main
from excavator_ros.model import cylinders, kinematics, trajectories
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import ConfigError, default_config_path, load_config
from excavator_ros.model.kinematics import ReachError
from excavator_ros.model.trajectories import PathError, TipPath
from excavator_ros.model.urdf import urdf_from_config

CFG = load_config()
ARM = Arm.from_config(CFG)
CONFIG_TEXT = default_config_path().read_text(encoding="utf-8")
#: A duration whose samples at digging.sample_rate_hz could never be held in memory (absurd, not just long).
ABSURD_DURATION_S = 1e9


# --------------------------------------------------------------------------------------------- helpers
def run_cli(*argv: str) -> tuple[int, str, str]:
    """Exit code, stdout, stderr of ``excavator argv`` in this process (argparse's SystemExit included)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def tree_state(root: Path) -> dict[str, tuple[str, int]]:
    """Every entry under ``root``: sha256 of a file ("dir" for a folder) and its mtime in ns."""
    state = {}
    for path in sorted(root.rglob("*")):
        digest = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
        state[str(path.relative_to(root))] = (digest, path.stat().st_mtime_ns)
    return state


def assert_cli_refuses(tmp_path: Path, argv: list, *named: str) -> str:
    """Run the CLI; it must fail with one clear line naming ``named`` and leave ``tmp_path`` untouched."""
    before = tree_state(tmp_path)
    code, _, err = run_cli(*argv)
    lines = err.splitlines()
    assert code != 0, err
    assert "Traceback" not in err, err
    assert len(lines) == 1, lines
    assert lines[0].startswith("excavator: error: "), lines[0]
    for text in named:
        assert str(text) in lines[0], (text, lines[0])
    assert tree_state(tmp_path) == before, "an existing file or folder was modified or created"
    return lines[0]


def write_path_csv(path: Path, t, xz, phi) -> Path:
    """A tip-path CSV (header t,x,z,pitch) of the given samples."""
    rows = np.column_stack([np.asarray(t, dtype=float), np.asarray(xz, dtype=float).reshape(-1, 2),
                            np.asarray(phi, dtype=float)])
    path.write_text("t,x,z,pitch\n" + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows))
    return path


def tip_path_of(q: np.ndarray, duration: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, tip xz, pitch) of joint samples ``q`` (N, 3) spread evenly over ``duration``."""
    q = np.asarray(q, dtype=float)
    return np.linspace(0.0, duration, len(q)), kinematics.tip_position(ARM, q), q.sum(axis=-1)


def config_variant(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped config with the text ``old`` replaced by ``new`` (``old`` must occur)."""
    assert old in CONFIG_TEXT, old
    path = tmp_path / "variant.yaml"
    path.write_text(CONFIG_TEXT.replace(old, new, 1), encoding="utf-8")
    return path


def raw_config() -> dict:
    return yaml.safe_load(CONFIG_TEXT)


def config_file(tmp_path: Path, raw: dict) -> Path:
    path = tmp_path / "edited.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


def mid_joints() -> np.ndarray:
    return 0.5 * (ARM.joint_lower + ARM.joint_upper)


def wrist_at_boom_foot() -> tuple[np.ndarray, float]:
    """A tip target whose wrist (pin C) is the boom foot itself: closer than |l1 - l2| (too close)."""
    phi = float(mid_joints().sum())
    return np.asarray(ARM.boom_foot) + ARM.lengths[2] * kinematics.unit(phi), phi


def beyond_boom_limit() -> np.ndarray:
    """Two joint samples whose boom angle lies beyond its upper limit (the rest in the middle)."""
    q = np.tile(mid_joints(), (2, 1))
    q[:, 0] = ARM.joint_upper[0] + np.array([0.05, 0.06])
    return q


def inside_limits_outside_stroke() -> np.ndarray:
    """Two joint samples inside every joint limit whose boom cylinder is shorter than its stroke allows:
    the joint limits enclose the strokes with a margin (config ``joints``), so the boom lower limit is it."""
    q = np.tile(mid_joints(), (2, 1))
    q[:, 0] = ARM.joint_lower[0] + np.array([0.01, 0.02])
    low, _ = cylinders.stroke_limits(ARM)
    assert np.all(cylinders.lengths(ARM, q)[:, 0] < low[0]), "precondition: boom cylinder below its stroke"
    return q


# ======================================================================================= model: reach
def test_ik_target_too_far_names_the_sample() -> None:
    good = trajectories.paper_path(CFG, "medium", rate_hz=10.0)
    xz = good.xz[:6].copy()
    xz[3] = np.asarray(ARM.boom_foot) + 2.0 * ARM.lengths.sum()
    with pytest.raises(ReachError) as err:
        kinematics.inverse(ARM, xz, good.phi[:6])
    assert (err.value.index, err.value.reason) == (3, "too far")
    assert str(err.value).startswith("point 3 ")


def test_ik_target_too_close() -> None:
    tip, phi = wrist_at_boom_foot()
    with pytest.raises(ReachError) as err:
        kinematics.inverse(ARM, tip, phi)
    assert err.value.reason == "too close"
    assert "too close" in str(err.value)


def test_ik_target_beyond_a_joint_limit() -> None:
    t, xz, phi = tip_path_of(beyond_boom_limit())
    with pytest.raises(ReachError) as err:
        kinematics.inverse(ARM, xz, phi)
    assert (err.value.reason, err.value.name, err.value.index) == ("joint limit", "boom_joint", 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["x", "z", "pitch"])
def test_ik_non_finite_target_is_refused(field: str, bad: float) -> None:
    good = trajectories.paper_path(CFG, "medium", rate_hz=10.0)
    xz, phi = good.xz[:5].copy(), good.phi[:5].copy()
    if field == "pitch":
        phi[2] = bad
    else:
        xz[2, "xz".index(field)] = bad
    with pytest.raises(ReachError) as err:
        kinematics.inverse(ARM, xz, phi)
    assert (err.value.index, err.value.reason) == (2, "not finite")
    assert "must be finite" in str(err.value)


def test_ik_motion_non_finite_velocity_is_refused() -> None:
    path = trajectories.paper_path(CFG, "medium", rate_hz=10.0)
    vel, acc, phid, phidd = path.derivatives()
    vel = vel.copy()
    vel[4, 1] = math.nan
    with pytest.raises(ReachError) as err:
        kinematics.inverse_motion(ARM, path.xz, vel, acc, path.phi, phid, phidd)
    assert (err.value.index, err.value.name) == (4, "tip_vel")


@pytest.mark.parametrize("end", ["below", "above"])
def test_cylinder_length_outside_its_stroke(end: str) -> None:
    low, high = cylinders.stroke_limits(ARM)
    c = np.tile(0.5 * (low + high), (4, 1))
    c[1, 1] = low[1] - 0.01 if end == "below" else high[1] + 0.01
    with pytest.raises(ReachError) as err:
        cylinders.joints_from_lengths(ARM, c)
    assert (err.value.index, err.value.reason, err.value.name) == (1, "stroke", "stick_cylinder")


@pytest.mark.parametrize("which", ["c", "cd", "cdd"])
def test_cylinder_non_finite_lengths_or_rates_are_refused(which: str) -> None:
    low, high = cylinders.stroke_limits(ARM)
    arrays = {"c": np.tile(0.5 * (low + high), (3, 1)), "cd": np.zeros((3, 3)), "cdd": np.zeros((3, 3))}
    arrays[which][2, 0] = math.nan
    with pytest.raises(ReachError) as err:
        cylinders.joints_from_lengths(ARM, arrays["c"], arrays["cd"], arrays["cdd"])
    assert (err.value.index, err.value.reason, err.value.name) == (2, "not finite", which)


# ======================================================================================= model: paths
@pytest.mark.parametrize("n, problem", [(0, "no points"), (1, "single point")])
def test_path_with_fewer_than_two_points(n: int, problem: str) -> None:
    with pytest.raises(PathError, match=problem):
        TipPath(np.arange(n, dtype=float), np.zeros((n, 2)), np.zeros(n))


@pytest.mark.parametrize("stamps", [[0.0, 0.5, 0.5, 1.0], [0.0, 0.6, 0.4, 1.0]])
def test_path_with_non_increasing_stamps(stamps: list) -> None:
    with pytest.raises(PathError, match=r"t\[2\]"):
        TipPath(np.array(stamps), np.zeros((4, 2)), np.zeros(4))


@pytest.mark.parametrize("field", ["t", "xz", "pitch"])
def test_path_with_non_finite_sample(field: str) -> None:
    arrays = {"t": np.arange(4.0), "xz": np.ones((4, 2)), "pitch": np.zeros(4)}
    arrays[field][(1, 0) if field == "xz" else 1] = math.nan
    named = "x" if field == "xz" else field
    with pytest.raises(PathError, match=rf"\b{named}\[1\] = nan: must be finite"):
        TipPath(arrays["t"], arrays["xz"], arrays["pitch"])


@pytest.mark.parametrize("xz_rows, pitch_rows, named", [(3, 4, "xz"), (4, 5, "pitch")])
def test_path_with_mismatched_array_lengths(xz_rows: int, pitch_rows: int, named: str) -> None:
    with pytest.raises(PathError, match=f"{named} has shape"):
        TipPath(np.arange(4.0), np.zeros((xz_rows, 2)), np.zeros(pitch_rows))


def test_unknown_profile() -> None:
    with pytest.raises(PathError, match="profile 'bogus': unknown"):
        trajectories.paper_path(CFG, "bogus")


@pytest.mark.parametrize("duration", [0.0, -7.5, math.nan, math.inf, ABSURD_DURATION_S])
def test_zero_negative_or_absurd_duration(duration: float) -> None:
    with pytest.raises(PathError, match="duration"):
        trajectories.paper_path(CFG, CFG.digging.standard_profile, duration)


def test_absurd_rate_is_refused_before_sampling() -> None:
    rate = 10.0 * CFG.digging.max_samples / CFG.digging.standard_duration_s
    with pytest.raises(PathError, match=f"rate_hz = {rate}:.*max_samples"):
        trajectories.paper_path(CFG, CFG.digging.standard_profile, rate_hz=rate)


def test_path_file_longer_than_the_limit(tmp_path: Path) -> None:
    t = [0.0, 2.0 * CFG.digging.max_duration_s]
    path = write_path_csv(tmp_path / "long.csv", *tip_path_of(np.tile(mid_joints(), (2, 1)), t[-1]))
    with pytest.raises(PathError, match="long.csv: duration.*max_duration_s"):
        trajectories.load_path_file(path, CFG)


@pytest.mark.parametrize("text, problem", [
    ("", "empty"),
    ("t,x,z,pitch\n", "at least 2"),
    ("t,x,z\n0,12,1\n1,12,1\n", "column 'pitch': missing"),
    ("t,x,z,pitch,w\n0,12,1,0,1\n1,12,1,0,1\n", "column 'w': unknown"),
    ("t,x,z,pitch,x\n0,12,1,0,12\n1,12,1,0,12\n", "column 'x': appears more than once"),
    ("t,x,z,pitch\n0,12,1,0\n1,12,1\n", "point 1 has 3 values"),
    ("t,x,z,pitch\n0,12,1,0\n1,twelve,1,0\n", "must be a number"),
])
def test_malformed_path_csv(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "path.csv"
    path.write_text(text)
    with pytest.raises(PathError) as err:
        trajectories.load_path_file(path)
    assert "path.csv" in str(err.value) and problem in str(err.value), str(err.value)


@pytest.mark.parametrize("text, problem", [
    ("t: [0, 1]\nx: [12, 12]\nz: [1]\npitch: [0, 0]\n", "z has 1 values"),
    ("t: [0, 1]\nx: 12\nz: [1, 1]\npitch: [0, 0]\n", "must be a list of numbers"),
    ("[1, 2, 3]\n", "must be a mapping"),
    ("t: [0, 1\n", "not valid YAML"),
])
def test_malformed_path_yaml(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "path.yaml"
    path.write_text(text)
    with pytest.raises(PathError) as err:
        trajectories.load_path_file(path)
    assert "path.yaml" in str(err.value) and problem in str(err.value), str(err.value)


def test_missing_path_file(tmp_path: Path) -> None:
    with pytest.raises(PathError, match="nope.csv: cannot read"):
        trajectories.load_path_file(tmp_path / "nope.csv")


# ====================================================================================== model: config
def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.yaml")


@pytest.mark.parametrize("text, problem", [
    ("links: [boom\n", "malformed YAML at line"),
    ("\x00\x01", "malformed YAML"),
    ("", "must be a mapping"),
    ("- 1\n- 2\n", "must be a mapping"),
])
def test_malformed_config_file(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert problem in str(err.value) and "\n" not in str(err.value)


def test_duplicated_config_key_is_refused(tmp_path: Path) -> None:
    """PyYAML keeps the last of two equal keys: a pasted duplicate would silently change a number."""
    path = config_variant(tmp_path, "gravity_m_s2: 9.80665", "gravity_m_s2: 9.80665\ngravity_m_s2: 1.0")
    with pytest.raises(ConfigError, match="duplicated key 'gravity_m_s2'"):
        load_config(path)


@pytest.mark.parametrize("keys, value, problem", [
    (("links", "boom", "mass_kg"), "36420.0", "must be a number"),
    (("links", "boom", "mass_kg"), True, "must be a number"),
    (("cylinders", "boom_cylinder", "count"), 2.5, "must be an integer"),
    (("base", "boom_foot_xz_m"), [1.2], "must be a list of 2 numbers"),
    (("links", "stick"), [1, 2], "must be a mapping"),
    (("soil", "active"), 3, "must be a string"),
    (("gravity_m_s2",), math.nan, "must be finite"),
    (("material", "density_kg_m3"), math.inf, "must be finite"),
])
def test_wrong_config_type(tmp_path: Path, keys: tuple, value, problem: str) -> None:
    raw = raw_config()
    node = raw
    for key in keys[:-1]:
        node = node[key]
    node[keys[-1]] = value
    with pytest.raises(ConfigError) as err:
        load_config(config_file(tmp_path, raw))
    assert ".".join(keys) in str(err.value) and problem in str(err.value), str(err.value)


@pytest.mark.parametrize("parent", [(), ("links", "boom"), ("soil", "sets", "table2")])
def test_unknown_config_key(tmp_path: Path, parent: tuple) -> None:
    raw = raw_config()
    node = raw
    for key in parent:
        node = node[key]
    node["colour"] = "yellow"
    with pytest.raises(ConfigError, match="unknown key") as err:
        load_config(config_file(tmp_path, raw))
    assert ".".join((*parent, "colour")) in str(err.value)


def test_missing_config_key(tmp_path: Path) -> None:
    raw = raw_config()
    del raw["cylinders"]["stick_cylinder"]["bore_m"]
    with pytest.raises(ConfigError, match="cylinders.stick_cylinder.bore_m: missing required key"):
        load_config(config_file(tmp_path, raw))


@pytest.mark.parametrize("key, value, problem", [
    ("k_s_Pa", -5.5, "must be >= 0"),
    ("epsilon_N_m3", -55.0, "must be >= 0"),
    ("N_N", -1.0, "must be >= 0"),
    ("k_p", 0.0, "must be > 0"),
    ("mu", -0.1, "must be >= 0"),
    ("mu", 7.0, "must be <= 1"),
])
def test_soil_data_outside_the_physical_range(tmp_path: Path, key: str, value: float, problem: str) -> None:
    raw = raw_config()
    raw["soil"]["sets"][CFG.soil.active][key] = value
    with pytest.raises(ConfigError) as err:
        load_config(config_file(tmp_path, raw))
    assert f"soil.sets.{CFG.soil.active}.{key}" in str(err.value) and problem in str(err.value)


@pytest.mark.parametrize("key, value, problem", [
    ("digging.max_duration_s", 1.0, "must be <= max_duration_s"),
    ("digging.max_samples", 1, "must be >= 2"),
    ("muck_pile.contact_tolerance_m", -1e-9, "must be >= 0"),
    ("soil.active", "clay", "must name one of the soil sets"),
    ("material.density_kg_m3", 0.0, "must be > 0"),
    ("muck_pile.face_angle_rad", 2.0, "must be in (0, pi/2)"),
    ("links.boom.colour", 1.0, "unknown key path"),
])
def test_bad_override(key: str, value, problem: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(overrides={key: value})
    assert problem in str(err.value) and key.rsplit(".", 1)[0] in str(err.value)


# ======================================================================================== model: URDF
def _urdf_variant(old: str, new: str) -> str:
    text = urdf_from_config(CFG)
    assert old in text, old
    return text.replace(old, new, 1)


@pytest.mark.parametrize("make, problem", [
    (lambda: urdf_from_config(CFG)[:200], "malformed XML"),
    (lambda: "<model/>", "expected <robot>"),
    (lambda: _urdf_variant('name="bucket_joint"', 'name="wrist_joint"'), "'bucket_joint' not found"),
    (lambda: _urdf_variant('<axis xyz="0 -1 0"', '<axis xyz="1 0 0"'), "must be revolute about (0, -1, 0)"),
])
def test_malformed_urdf(make, problem: str) -> None:
    with pytest.raises(ValueError) as err:
        Arm.from_urdf(make(), CFG)
    assert problem in str(err.value), str(err.value)


def test_missing_urdf_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="nope.urdf: cannot read file"):
        Arm.from_urdf(tmp_path / "nope.urdf", CFG)


# ================================================================================================ CLI
@pytest.fixture
def out_dir(tmp_path: Path) -> Path:
    """Where a run would go (must not exist afterwards), next to a pre-existing file that must survive."""
    (tmp_path / "precious.txt").write_text("do not touch")
    return tmp_path / "run"


def _dig_path(tmp_path: Path, out: Path, *lines: str, suffix: str = ".csv") -> list:
    path = tmp_path / f"path{suffix}"
    path.write_text("".join(line + "\n" for line in lines))
    return ["dig", "--path", path, "--out", out]


@pytest.mark.parametrize("lines, problem", [
    ((), "empty"),
    (("t,x,z,pitch", "0,12,1,0"), "single point"),
    (("t,x,z,pitch", "0,12,1,0", "1,nan,1,0"), "must be finite"),
    (("t,x,z,pitch", "0,12,1,0", "1,12,1,inf"), "must be finite"),
    (("t,x,z,pitch", "0,12,1,0", "1,12,1,0", "0.5,12,1,0"), "t[2]"),
    (("t,x,z,pitch", "0,12,1,0", "1,12,1"), "point 1 has 3 values"),
    (("t,x,z", "0,12,1", "1,12,1"), "pitch"),
])
def test_cli_dig_bad_path_file(tmp_path: Path, out_dir: Path, lines: tuple, problem: str) -> None:
    assert_cli_refuses(tmp_path, _dig_path(tmp_path, out_dir, *lines), "--path", "path.csv", problem)


def test_cli_dig_path_too_close(tmp_path: Path, out_dir: Path) -> None:
    tip, phi = wrist_at_boom_foot()
    path = write_path_csv(tmp_path / "close.csv", [0.0, 1.0], [tip, tip + [0.01, 0.0]], [phi, phi])
    assert_cli_refuses(tmp_path, ["dig", "--path", path, "--out", out_dir], "--path", "close.csv", "too close")


def test_cli_dig_path_beyond_a_joint_limit(tmp_path: Path, out_dir: Path) -> None:
    path = write_path_csv(tmp_path / "limit.csv", *tip_path_of(beyond_boom_limit()))
    assert_cli_refuses(tmp_path, ["dig", "--path", path, "--out", out_dir], "--path", "limit.csv", "boom_joint",
                       "joint limit")


def test_cli_dig_path_beyond_a_cylinder_stroke(tmp_path: Path, out_dir: Path) -> None:
    path = write_path_csv(tmp_path / "stroke.csv", *tip_path_of(inside_limits_outside_stroke()))
    assert_cli_refuses(tmp_path, ["dig", "--path", path, "--out", out_dir], "--path", "stroke.csv",
                       "boom_cylinder", "stroke")


def test_cli_dig_duration_contradicts_the_path_file(tmp_path: Path, out_dir: Path) -> None:
    path = write_path_csv(tmp_path / "p.csv", *tip_path_of(np.tile(mid_joints(), (3, 1)), duration=2.0))
    assert_cli_refuses(tmp_path, ["dig", "--path", path, "--duration", "3", "--out", out_dir], "--path",
                       "lasts 2")


@pytest.mark.parametrize("duration", ["0", "-0", "inf", repr(ABSURD_DURATION_S)])
def test_cli_dig_zero_or_absurd_duration(tmp_path: Path, out_dir: Path, duration: str) -> None:
    assert_cli_refuses(tmp_path, ["dig", "--duration", duration, "--out", out_dir], "--duration", duration)


def test_cli_dig_path_file_longer_than_the_limit(tmp_path: Path, out_dir: Path) -> None:
    duration = 2.0 * CFG.digging.max_duration_s
    path = write_path_csv(tmp_path / "long.csv", *tip_path_of(np.tile(mid_joints(), (2, 1)), duration))
    assert_cli_refuses(tmp_path, ["dig", "--path", path, "--out", out_dir], "--path", "long.csv",
                       "digging.max_duration_s")


def test_cli_optimize_absurd_duration(tmp_path: Path, out_dir: Path) -> None:
    duration = repr(ABSURD_DURATION_S)
    assert_cli_refuses(tmp_path, ["optimize", "--objective", "energy", "--duration", duration, "--out", out_dir],
                       "--duration", duration, "digging.max_duration_s")


@pytest.mark.parametrize("old, new, named", [
    ("gravity_m_s2: 9.80665", "gravity_m_s2: [9.8", "malformed YAML"),
    ("mass_kg: 36420.0", "mass_kg: heavy", "links.boom.mass_kg"),
    ("gravity_m_s2: 9.80665", "gravity_m_s2: 9.80665\ncolour: yellow", "colour"),
    ("gravity_m_s2: 9.80665", "gravity_m_s2: 9.80665\ngravity_m_s2: 1.0", "duplicated key"),
    ("epsilon_N_m3: 55.0", "epsilon_N_m3: -55.0", "soil.sets.table2.epsilon_N_m3"),
])
def test_cli_dig_bad_config(tmp_path: Path, out_dir: Path, old: str, new: str, named: str) -> None:
    config = config_variant(tmp_path, old, new)
    assert_cli_refuses(tmp_path, ["dig", "--config", config, "--out", out_dir], "--config", "variant.yaml", named)


@pytest.mark.parametrize("command", [["dig"], ["study"], ["urdf"], ["report", "BAG"]])
def test_cli_output_under_a_regular_file_cannot_be_written(tmp_path: Path, command: list) -> None:
    """Root ignores chmod, so "cannot be written" is a path whose parent is a regular file."""
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    (tmp_path / "bag").mkdir()
    argv = [tmp_path / "bag" if a == "BAG" else a for a in command]
    assert_cli_refuses(tmp_path, [*argv, "--out", blocker / "out"], "--out", blocker / "out")


@pytest.mark.parametrize("command", [["optimize", "--objective", "energy"], ["urdf"]])
def test_cli_existing_output_is_refused(tmp_path: Path, command: list) -> None:
    existing = tmp_path / "exists"
    if command[0] == "urdf":
        existing.write_text("mine")
    else:
        existing.mkdir()
        (existing / "keep.txt").write_text("mine")
    assert_cli_refuses(tmp_path, [*command, "--out", existing], "--out", existing, "already exists")


def _bag_dir(tmp_path: Path, content: bytes, metadata: str | None = None) -> Path:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(content)
    if metadata is not None:
        (bag / "metadata.yaml").write_text(metadata)
    return bag


MCAP_MAGIC = b"\x89MCAP0\r\n"


@pytest.mark.parametrize("content, metadata, problem", [
    (b"not an mcap file at all", None, "bag-repair"),
    (MCAP_MAGIC + bytes(range(256)) * 4, None, "bag-repair"),
    (MCAP_MAGIC + bytes(range(256)) * 4, "rosbag2_bagfile_information: {version: 9}\n", "BAG"),
    (b"", "rosbag2_bagfile_information: [\n", "BAG"),
])
def test_cli_report_of_a_corrupted_bag(tmp_path: Path, out_dir: Path, content: bytes, metadata, problem) -> None:
    bag = _bag_dir(tmp_path, content, metadata)
    assert_cli_refuses(tmp_path, ["report", bag, "--out", out_dir], "BAG", bag, problem)


def test_cli_report_of_a_truncated_bag(tmp_path: Path, out_dir: Path) -> None:
    """A real bag cut in the middle of its data (no summary, no metadata.yaml)."""
    from excavator_ros.io import bags
    source = tmp_path / "source"
    writer = bags.BagWriter(source)
    writer.add_topic("robot_description", "std_msgs/msg/String")
    text = bags.TYPESTORE.types["std_msgs/msg/String"](data=ARM.urdf_text)
    for i in range(20):
        writer.write("robot_description", i, bytes(bags.TYPESTORE.serialize_cdr(text, "std_msgs/msg/String")))
        writer.flush()
    writer.close()
    data = next(source.glob("*.mcap")).read_bytes()
    bag = _bag_dir(tmp_path, data[: len(data) // 2])
    assert_cli_refuses(tmp_path, ["report", bag, "--out", out_dir], "BAG", bag, "bag-repair")


def test_cli_report_of_a_bag_without_the_state_topics(tmp_path: Path, out_dir: Path) -> None:
    from excavator_ros.io import bags
    bag = tmp_path / "bag"
    writer = bags.BagWriter(bag)
    writer.add_topic("robot_description", "std_msgs/msg/String")
    msg = bags.TYPESTORE.types["std_msgs/msg/String"](data=ARM.urdf_text)
    writer.write("robot_description", 0, bytes(bags.TYPESTORE.serialize_cdr(msg, "std_msgs/msg/String")))
    writer.close()
    assert_cli_refuses(tmp_path, ["report", bag, "--out", out_dir], "BAG", bag, "joint_states")


def test_cli_bag_repair_of_a_file_that_is_no_bag(tmp_path: Path) -> None:
    bag = _bag_dir(tmp_path, b"not an mcap file at all")
    assert_cli_refuses(tmp_path, ["bag-repair", bag], "BAG_DIR", bag, "not an MCAP file")
