"""io.bags without ROS: raw writing, CDR stamps, crash survival (truncation anywhere) and repair."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from excavator_ros.io import bags

JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
LATCHED = bags.qos_profile("KEEP_LAST", 1, "RELIABLE", "TRANSIENT_LOCAL")
STREAM = bags.qos_profile("KEEP_ALL", 0, "RELIABLE", "VOLATILE")


def _joint_state_cdr(t: float, position: np.ndarray) -> bytes:
    msg_cls = bags.TYPESTORE.types[JOINT_STATE]
    header_cls = bags.TYPESTORE.types["std_msgs/msg/Header"]
    time_cls = bags.TYPESTORE.types["builtin_interfaces/msg/Time"]
    sec = int(np.floor(t))
    stamp = time_cls(sec=sec, nanosec=int(round((t - sec) * 1e9)))
    msg = msg_cls(header=header_cls(stamp=stamp, frame_id=""), name=["a", "b", "c"],
                  position=np.asarray(position, dtype=np.float64), velocity=np.zeros(3), effort=np.zeros(3))
    return bytes(bags.TYPESTORE.serialize_cdr(msg, JOINT_STATE))


def _string_cdr(text: str) -> bytes:
    return bytes(bags.TYPESTORE.serialize_cdr(bags.TYPESTORE.types[STRING](data=text), STRING))


def _write(path: Path, n: int, flush_every: int, storage: str = "mcap") -> np.ndarray:
    """A bag of n JointStates (flushed every flush_every) and one latched String; returns the stamps."""
    t = np.arange(n) * 0.01 + 3.0
    writer = bags.BagWriter(path, storage=storage, custom_data={"profile": "deep", "duration": "2.0"})
    writer.add_topic("joint_states", JOINT_STATE, [STREAM])
    writer.add_topic("robot_description", STRING, [LATCHED])
    writer.write("robot_description", 0, _string_cdr("<robot/>"))
    for i, ti in enumerate(t):
        data = _joint_state_cdr(float(ti), np.array([ti, 2 * ti, 3 * ti]))
        writer.write("joint_states", bags.cdr_leading_time_ns(data), data)
        if (i + 1) % flush_every == 0:
            writer.flush()
    return t, writer


def test_cdr_stamp_is_the_header_stamp():
    data = _joint_state_cdr(12.345678901, np.zeros(3))
    assert bags.cdr_leading_time_ns(data) == 12_345_678_901
    assert bags.leads_with_time(JOINT_STATE)
    assert bags.leads_with_time("rosgraph_msgs/msg/Clock")
    assert not bags.leads_with_time(STRING)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_closed_bag_round_trip(tmp_path, storage):
    t, writer = _write(tmp_path / "bag", 50, 7, storage)
    writer.close()
    info = bags.bag_info(tmp_path / "bag")
    assert info.counts == {"joint_states": 50, "robot_description": 1}
    assert info.custom_data == {"profile": "deep", "duration": "2.0"}
    series = bags.joint_series(bags.read_messages(tmp_path / "bag")["joint_states"])
    np.testing.assert_allclose(series.t, t, atol=1e-9)
    np.testing.assert_allclose(series.position[:, 1], 2 * t)
    assert series.position.dtype == np.float64
    assert "intact" in bags.repair(tmp_path / "bag")


def test_existing_bag_is_never_overwritten(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "keep").write_text("x")
    with pytest.raises(bags.BagError, match="already exists"):
        bags.BagWriter(tmp_path / "bag")
    assert (tmp_path / "bag" / "keep").read_text() == "x"


def test_repair_after_kill_at_any_byte(tmp_path):
    """A writer that stops at any byte (as after SIGKILL) leaves a bag that repair makes readable, holding
    every message flushed before the cut, in order, with the custom data."""
    n, every = 130, 20          # the last 10 messages are still in the unflushed chunk when "killed"
    t, writer = _write(tmp_path / "src", n, every)
    writer._writer.storage.bio.flush()        # the state on disk at a kill: flushed chunks + buffered tail
    source = next((tmp_path / "src").glob("*.mcap"))
    data = source.read_bytes()
    flushed = n // every * every
    rng = np.random.default_rng(0)
    cuts = np.unique(np.concatenate([rng.integers(len(data) // 2, len(data) + 1, 12), [len(data)]]))
    seen_complete = False
    for cut in cuts:
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        (bag / f"cut{cut}.mcap").write_bytes(data[:cut])
        assert "repaired" in bags.repair(bag)
        info = bags.bag_info(bag)
        got = info.counts.get("joint_states", 0)
        assert got <= n and got % every == 0
        if cut == len(data):
            assert got == flushed
            seen_complete = True
        if got:
            series = bags.joint_series(bags.read_messages(bag)["joint_states"])
            np.testing.assert_allclose(series.t, t[:got], atol=1e-9)
            assert info.custom_data["profile"] == "deep"
        with Reader(bag) as reader:       # rosbags' own reader accepts it too
            assert reader.message_count == sum(info.counts.values())
    assert seen_complete
    shutil.rmtree(tmp_path / "src")


def test_repair_sqlite_without_metadata(tmp_path):
    t, writer = _write(tmp_path / "bag", 30, 10, "sqlite3")
    writer.flush()
    writer._writer.storage.conn.close()     # as after a kill: committed rows, no metadata.yaml
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    bags.repair(tmp_path / "bag")
    info = bags.bag_info(tmp_path / "bag")
    assert info.counts["joint_states"] == 30
    assert info.custom_data["duration"] == "2.0"


def test_repair_rejects_a_folder_without_bag(tmp_path):
    with pytest.raises(bags.BagError, match="expected one .mcap or .db3"):
        bags.repair(tmp_path)
