"""BagWriter's MCAP hot path (excavator_ros.io.bags.BagWriter.write) against rosbags' own Writer.write.

The fast path appends message records to rosbags' pending chunk itself; the bag must be byte for byte the
one rosbags writes, across chunk boundaries, flushes, out-of-order time stamps and several topics, and
read back with the same messages.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from excavator_ros.io import bags
from excavator_ros.io.topics import TOPICS

TOPIC_TYPES = {"/joint_states": "joint_states", "/bucket_tip": "bucket_tip", "/clock": "/clock",
               "/run_status": "run_status"}


class RosbagsWrite(bags.BagWriter):
    """The reference: every message through rosbags' ``Writer.write``."""

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._connections[topic], timestamp_ns, data)
        self.counts[topic] += 1


def _messages(n: int) -> list[tuple[str, int, bytes]]:
    rng = np.random.default_rng(3)
    names = list(TOPIC_TYPES)
    stamps = np.cumsum(rng.integers(0, 2_000_000, n)) + 10**9
    stamps[rng.integers(0, n, n // 50)] -= 5_000_000            # some out of order, some repeated
    return [(names[k % len(names)], int(stamps[k]), rng.bytes(int(rng.integers(12, 700))))
            for k in range(n)]


def _write(cls: type, path: Path, messages, flush_every: int) -> bags.BagWriter:
    writer = cls(path, "mcap", {"profile": "medium"})
    for topic, name in TOPIC_TYPES.items():
        writer.add_topic(topic, TOPICS[name].msgtype, [TOPICS[name].bag_qos])
    for k, (topic, stamp, data) in enumerate(messages):
        writer.write(topic, stamp, data)
        if k % flush_every == flush_every - 1:
            writer.flush()
    writer.close()
    return writer


def test_fast_mcap_write_is_byte_identical_to_rosbags(tmp_path: Path) -> None:
    messages = _messages(9000)                                   # ~3 MB: several 1 MiB chunks
    (tmp_path / "fast").mkdir()
    (tmp_path / "reference").mkdir()
    fast = _write(bags.BagWriter, tmp_path / "fast" / "bag", messages, flush_every=2500)
    reference = _write(RosbagsWrite, tmp_path / "reference" / "bag", messages, flush_every=2500)
    assert fast.counts == reference.counts
    for name in ("bag.mcap", "metadata.yaml"):
        assert (tmp_path / "fast" / "bag" / name).read_bytes() == (tmp_path / "reference" / "bag" / name).read_bytes()
    info = bags.bag_info(tmp_path / "fast" / "bag")
    assert info.counts == {topic: sum(m[0] == topic for m in messages) for topic in TOPIC_TYPES}
    assert info.start_ns == min(m[1] for m in messages)
    assert info.end_ns == max(m[1] for m in messages) + 1           # rosbags: the end is exclusive
