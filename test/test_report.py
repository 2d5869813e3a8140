"""The report of one dig (cli/report.py): from a RunSeries and from a bag written here with rosbags.

The bag is written independently of the nodes (rosbags ``Writer``, format version 9, the ROS 2 Kilted type
store), from a run of the pure model, with the topics and conventions of docs/architecture.md (pin forces
in the frame of the body they act on). Reading it back must give the same summary as
``analysis.summarize`` of the run itself.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from excavator_ros.cli import report
from excavator_ros.cli.main import main
from excavator_ros.model import analysis, kinematics, pipeline
from excavator_ros.model.analysis import RunSeries
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import CYLINDER_NAMES, JOINT_NAMES, load_config

TYPESTORE = get_typestore(Stores.ROS2_KILTED)
CFG = load_config()
ARM = Arm.from_config(CFG)
#: A short coarse dig keeps the test quick; rate and duration are inputs like any other.
RATE_HZ = 40.0
DURATION_S = 2.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
UNIT_SUFFIXES = ("_s", "_rad", "_rad_s", "_N_m", "_m", "_m_s", "_N", "_W")


@pytest.fixture(scope="module")
def dig() -> pipeline.DigResult:
    return pipeline.run_dig(ARM, "deep", DURATION_S, rate_hz=RATE_HZ)


@pytest.fixture(scope="module")
def series(dig: pipeline.DigResult) -> RunSeries:
    return dig.to_series()


def assert_same_summary(actual: object, expected: object, path: str = "summary") -> None:
    """Nested equality; floats to 1e-9 relative (time stamps cross a nanosecond round trip)."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), (path, actual, expected)
        for key in expected:
            assert_same_summary(actual[key], expected[key], f"{path}.{key}")
    elif isinstance(expected, float):
        assert actual == pytest.approx(expected, rel=1e-9, abs=1e-12), path
    else:
        assert actual == expected, path


# ---------------------------------------------------------------------------------- writing a bag
def _time(t: float):
    ns = int(round(t * 1e9))
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(t: float, frame: str = ""):
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=_time(t), frame_id=frame)


def _joint_state(t: float, names, position, velocity, effort):
    return TYPESTORE.types["sensor_msgs/msg/JointState"](
        header=_header(t), name=list(names), position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64), effort=np.array(effort, dtype=np.float64))


def _vector(xyz):
    return TYPESTORE.types["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _wrench(t: float, frame: str, force, torque):
    wrench = TYPESTORE.types["geometry_msgs/msg/Wrench"](force=_vector(force), torque=_vector(torque))
    return TYPESTORE.types["geometry_msgs/msg/WrenchStamped"](header=_header(t, frame), wrench=wrench)


def _pose(t: float, x: float, z: float, phi: float):
    types = TYPESTORE.types
    position = types["geometry_msgs/msg/Point"](x=float(x), y=0.0, z=float(z))
    orientation = types["geometry_msgs/msg/Quaternion"](x=0.0, y=-math.sin(phi / 2), z=0.0, w=math.cos(phi / 2))
    return types["geometry_msgs/msg/PoseStamped"](
        header=_header(t, "base_link"), pose=types["geometry_msgs/msg/Pose"](position=position, orientation=orientation))


def write_bag(path: Path, dig: pipeline.DigResult, namespace: str = "", drop_last: tuple[str, ...] = (),
              custom: bool = True) -> None:
    """A bag of ``dig`` with the contract's topics; ``drop_last``: topics that miss the last sample."""
    series = dig.to_series()
    names_power = (*CYLINDER_NAMES, "total")
    rotations = kinematics.transforms(ARM, series.joint_position)[..., :3, :3]      # body -> base_link
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if custom:
        writer.set_custom_data("profile", series.profile)
        writer.set_custom_data("duration_s", json.dumps(series.duration_s))
        writer.set_custom_data("condition", series.condition)
    writer.open()
    types = {"joint_states": "sensor_msgs/msg/JointState", "cylinder_states": "sensor_msgs/msg/JointState",
             "cylinder_power": "sensor_msgs/msg/JointState", "bucket_tip": "geometry_msgs/msg/PoseStamped",
             "digging_force": "geometry_msgs/msg/WrenchStamped", "bucket_load": "geometry_msgs/msg/WrenchStamped",
             "pin_forces/a": "geometry_msgs/msg/WrenchStamped", "pin_forces/b": "geometry_msgs/msg/WrenchStamped",
             "pin_forces/c": "geometry_msgs/msg/WrenchStamped", "bucket_tip_path": "nav_msgs/msg/Path"}
    conns = {name: writer.add_connection(f"{namespace}/{name}", msgtype, typestore=TYPESTORE)
             for name, msgtype in types.items()}

    def put(name: str, t: float, msg) -> None:
        writer.write(conns[name], int(round(t * 1e9)), TYPESTORE.serialize_cdr(msg, types[name]))

    poses = [_pose(t, x, z, phi) for t, (x, z), phi in zip(dig.commanded.t, dig.commanded.xz, dig.commanded.phi)]
    put("bucket_tip_path", 0.0, TYPESTORE.types["nav_msgs/msg/Path"](header=_header(0.0, "base_link"), poses=poses))
    n = series.t.shape[0]
    pitch = series.joint_position.sum(axis=1)
    for i, t in enumerate(series.t):
        last = i == n - 1
        msgs = {
            "joint_states": _joint_state(t, JOINT_NAMES, series.joint_position[i], series.joint_velocity[i],
                                         series.joint_effort[i]),
            # names deliberately out of order: the reader must go by name
            "cylinder_states": _joint_state(t, CYLINDER_NAMES[::-1], series.cylinder_length[i, ::-1],
                                            series.cylinder_rate[i, ::-1], series.cylinder_force[i, ::-1]),
            "cylinder_power": _joint_state(t, names_power, np.zeros(4), np.zeros(4),
                                           np.append(series.power[i], series.total_power[i])),
            "bucket_tip": _pose(t, *series.tip_xz[i], pitch[i]),
            "digging_force": _wrench(t, "base_link", [series.digging_force_xz[i, 0], 0.0, series.digging_force_xz[i, 1]],
                                     [0.0, 0.0, 0.0]),
            "bucket_load": _wrench(t, "base_link", [series.bucket_load_xz[i, 0], 0.0, series.bucket_load_xz[i, 1]],
                                   [0.0, 0.0, 0.0]),
        }
        for k, (pin, body) in enumerate(zip("abc", ARM.link_names)):
            wrench = series.pin_force[pin.upper()][i]
            to_body = rotations[i, k].T
            msgs[f"pin_forces/{pin}"] = _wrench(t, body, to_body @ wrench[:3], to_body @ wrench[3:])
        for name, msg in msgs.items():
            if not (last and name in drop_last):
                put(name, t, msg)
    writer.close()


# ------------------------------------------------------------------------------------------ tests
def test_report_from_a_run_series(series: RunSeries, tmp_path: Path) -> None:
    out = tmp_path / "report"
    summary = report.write_report(series, ARM, out)
    assert summary == analysis.summarize(series, CFG)
    assert json.loads((out / report.SUMMARY_FILE).read_text()) == json.loads(json.dumps(summary))
    for name in report.FIGURES.values():
        data = (out / name).read_bytes()
        assert len(data) > 5000, name
        if name.endswith(".png"):
            assert data.startswith(PNG_MAGIC)
            with Image.open(out / name) as image:
                assert min(image.size) > 200
        else:
            with Image.open(out / name) as image:
                assert image.format == "GIF"
                assert image.n_frames == min(report.ANIMATION_FRAMES, series.t.shape[0])


def test_timeseries_csv_has_one_row_per_sample_and_unit_named_columns(series: RunSeries, tmp_path: Path) -> None:
    path = tmp_path / "timeseries.csv"
    report.write_timeseries_csv(series, path)
    with path.open() as stream:
        header = next(csv.reader(stream))
    for joint in JOINT_NAMES:
        assert f"{joint}_position_rad" in header
    for cylinder in CYLINDER_NAMES:
        assert {f"{cylinder}_length_m", f"{cylinder}_force_N", f"{cylinder}_power_W"} <= set(header)
    assert header[0] == "t_s"
    assert all(name.endswith(UNIT_SUFFIXES) for name in header), [n for n in header if not n.endswith(UNIT_SUFFIXES)]
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (series.t.shape[0], len(header))
    column = dict(zip(header, table.T))
    np.testing.assert_allclose(column["stick_cylinder_force_N"], series.cylinder_force[:, 1], rtol=1e-9)
    np.testing.assert_allclose(column["total_power_W"], series.power.sum(axis=1), rtol=1e-9)
    np.testing.assert_allclose(column["tip_z_m"], series.tip_xz[:, 1], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("namespace", ["", "/ex1"])
def test_bag_reads_back_to_the_same_series_and_summary(dig, series: RunSeries, namespace: str, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, dig, namespace)
    back = report.series_from_bag(bag, ARM)
    assert (back.profile, back.condition, back.duration_s) == (series.profile, series.condition, series.duration_s)
    np.testing.assert_allclose(back.t, series.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(back.cylinder_force, series.cylinder_force)
    np.testing.assert_array_equal(back.power, series.power)
    for pin in ("A", "B", "C"):               # body frame -> base_link by the reader
        np.testing.assert_allclose(back.pin_force[pin], series.pin_force[pin], rtol=1e-12, atol=1e-6)
    np.testing.assert_array_equal(back.commanded_tip_xz, series.commanded_tip_xz)
    assert_same_summary(analysis.summarize(back, CFG), analysis.summarize(series, CFG))


def test_a_sample_missing_on_one_topic_is_dropped_from_all(dig, series: RunSeries, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, dig, drop_last=("bucket_load",))
    back = report.series_from_bag(bag, ARM)
    assert back.t.shape[0] == series.t.shape[0] - 1
    np.testing.assert_array_equal(back.cylinder_force, series.cylinder_force[:-1])


def test_bag_without_custom_data_falls_back_to_the_commanded_path(dig, series: RunSeries, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, dig, custom=False)
    back = report.series_from_bag(bag, ARM)
    assert back.profile == "custom"
    assert back.condition == "mixed"
    assert back.duration_s == pytest.approx(dig.commanded.duration, abs=1e-9)


def test_excavator_report_on_a_bag_writes_the_summary(dig, series: RunSeries, tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, dig)
    out = tmp_path / "report"
    assert main(["report", str(bag), "--out", str(out)]) == 0
    assert_same_summary(json.loads((out / report.SUMMARY_FILE).read_text()), analysis.summarize(series, CFG))
    assert (out / report.TIMESERIES_FILE).stat().st_size > 0


def test_bag_missing_a_topic_is_one_clear_error(dig, tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, dig, drop_last=())
    # a second bag without pin forces: rebuild from the first, leaving pin_forces/c out
    from rosbags.rosbag2 import Reader
    partial = tmp_path / "partial"
    with Reader(bag) as reader, Writer(partial, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
                 for c in reader.connections if c.topic != "/pin_forces/c"}
        for conn, timestamp, data in reader.messages():
            if conn.topic in conns:
                writer.write(conns[conn.topic], timestamp, data)
    code = main(["report", str(partial), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2
    assert len(err) == 1 and "pin_forces/c" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "r").exists()
