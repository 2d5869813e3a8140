"""Vectorised CDR serialisation of a run's messages, without rclpy (docs/topics.md, simulator).

Every message a run streams on one topic has the same layout: the names, frame ids and sequence lengths
are fixed for the run, only the stamp and the float64 numbers change. So the CDR bytes of all N samples
are one (N, size) array: the template message's bytes repeated, with the stamp and every number column
written in by numpy, a few vectorised copies per run instead of one Python serialisation per message.
The simulator then publishes slices of those bytes (rclpy ``Publisher.publish(bytes)``: the serialized
message goes to the middleware untouched), which is what doubles the messages per second a run can carry.

The layout is found, not assumed: :func:`layout` serializes one template message (rosbags, which zeroes
every padding byte, so rows and bags are deterministic byte for byte) whose number slots hold distinct
sentinel values (:func:`sentinels`) and locates each sentinel's 8 bytes, which must occur exactly once
(:meth:`RowLayout.from_template`). Each row is then byte for byte rosbags' serialization of that sample's
message, and rclpy deserializes it to the same values (test/test_cdr.py).

The leading stamp of a Header or Clock message (``bags.leads_with_time``) sits right after the 4-byte
encapsulation header: int32 sec, uint32 nanosec (``bags.cdr_leading_time_ns`` reads it back).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from rosbags.interfaces import Nodetype

from excavator_ros.io.bags import TYPESTORE, leads_with_time

#: Byte offset of the leading builtin_interfaces/Time (after the encapsulation header).
STAMP_OFFSET = 4
_LITTLE_ENDIAN_IDS = (0x01, 0x03)     # CDR_LE, PL_CDR_LE (second byte of the encapsulation header)


class CdrLayoutError(ValueError):
    """A template whose slots cannot be located (a sentinel missing, repeated or not 8-byte aligned)."""


def default_message(msgtype: str) -> object:
    """A rosbags message of ``msgtype`` with every field zero, empty or default-constructed."""
    fields = TYPESTORE.fielddefs[msgtype][1]
    return TYPESTORE.types[msgtype](**{name: _default(node) for name, node in fields})


def _default(node: tuple) -> object:
    kind, detail = node
    if kind == Nodetype.NAME:
        return default_message(detail)
    if kind == Nodetype.BASE:
        return "" if detail[0] == "string" else False if detail[0] == "bool" else 0
    (element_kind, element), length = detail
    if element_kind == Nodetype.BASE and element[0] not in ("string", "bool"):
        return np.zeros(length if kind == Nodetype.ARRAY else 0, dtype=np.dtype(_NUMPY_TYPES.get(element[0],
                                                                                               element[0])))
    return [_default(detail[0]) for _ in range(length if kind == Nodetype.ARRAY else 0)]


_NUMPY_TYPES = {"float32": "<f4", "float64": "<f8", "byte": "u1", "char": "u1", "octet": "u1"}


def layout(msgtype: str, fixed: dict[str, object], slots: dict[str, int]) -> RowLayout:
    """The row layout of ``msgtype`` messages whose fields ``fixed`` (path -> value, e.g. ``name`` or
    ``header.frame_id``) are the same in every sample and whose float64 fields ``slots`` (path -> 0 for a
    scalar, k for a k-element sequence) change per sample; paths are dotted attribute names."""
    if not leads_with_time(msgtype):
        raise CdrLayoutError(f"{msgtype} does not start with a time stamp")
    msg = default_message(msgtype)
    for path, value in fixed.items():
        _set(msg, path, value)
    marks = iter(sentinels(sum(max(width, 1) for width in slots.values())))
    slot_sentinels = {}
    for path, width in slots.items():
        mark = np.array([next(marks) for _ in range(max(width, 1))])
        _set(msg, path, mark if width else float(mark[0]))
        slot_sentinels[path] = mark
    return RowLayout.from_template(bytes(TYPESTORE.serialize_cdr(msg, msgtype)), slot_sentinels)


def _set(msg: object, path: str, value: object) -> None:
    *parents, leaf = path.split(".")
    setattr(functools.reduce(getattr, parents, msg), leaf, value)


def sentinels(count: int) -> np.ndarray:
    """``count`` distinct float64 values whose 8-byte patterns do not occur in ordinary messages (every byte
    nonzero and none printable-ASCII-only: tiny negative numbers, about -1e-281), used to mark the number
    slots of a template message."""
    if not 0 <= count <= 255 * 64:
        raise CdrLayoutError(f"{count} sentinels requested: 0 .. {255 * 64} supported")
    k = np.arange(count, dtype=np.uint64)
    bits = np.uint64(0x8A5C3E1B7D29C000) + (k // np.uint64(255) << np.uint64(8)) + k % np.uint64(255) + np.uint64(1)
    return bits.astype("<u8").view("<f8")


@dataclass(frozen=True)
class RowLayout:
    """Where the number slots of one message type (fixed names and lengths, a leading stamp) lie.

    ``slots`` maps a slot name to the byte offsets of its values (one offset per column of that slot:
    1 for a scalar field, k for a k-element sequence).
    """

    template: bytes
    slots: dict[str, tuple[int, ...]]

    @property
    def size(self) -> int:
        return len(self.template)

    @classmethod
    def from_template(cls, data: bytes, slot_sentinels: dict[str, np.ndarray]) -> RowLayout:
        """The layout of ``data``, a serialized message whose slot ``name`` holds ``slot_sentinels[name]``
        (one sentinel per value, all distinct)."""
        if len(data) < STAMP_OFFSET or data[1] not in _LITTLE_ENDIAN_IDS:
            raise CdrLayoutError(f"template of {len(data)} bytes is not little-endian CDR")
        slots = {}
        for name, values in slot_sentinels.items():
            offsets = []
            for value in np.atleast_1d(np.asarray(values, dtype="<f8")):
                pattern = value.tobytes()
                at = data.find(pattern)
                if at < 0 or data.find(pattern, at + 1) >= 0:
                    raise CdrLayoutError(f"slot {name}: sentinel {value!r} found "
                                         f"{'no' if at < 0 else 'more than one'} time in the template")
                if (at - STAMP_OFFSET) % 8:
                    raise CdrLayoutError(f"slot {name}: value at byte {at} is not 8-byte aligned")
                offsets.append(at)
            slots[name] = tuple(offsets)
        return cls(bytes(data), slots)

    def blank(self, count: int) -> np.ndarray:
        """(count, size) uint8 rows holding the template: a buffer for :meth:`fill` (the fixed bytes of
        the template are never written again, so the buffer is reused chunk after chunk)."""
        return np.tile(np.frombuffer(self.template, dtype=np.uint8), (count, 1))

    def rows(self, sec: np.ndarray, nanosec: np.ndarray,
             columns: dict[str, np.ndarray]) -> np.ndarray:
        """(N, size) uint8: the template with row ``i`` stamped ``(sec[i], nanosec[i])`` and slot ``name``
        filled from ``columns[name]`` ((N,) or (N, k) float64, k = the slot's number of values)."""
        n = len(next(iter(columns.values()))) if columns else len(sec)
        out = self.blank(n)
        self.fill(out, sec, nanosec, columns)
        return out

    def fill(self, out: np.ndarray, sec: np.ndarray, nanosec: np.ndarray,
             columns: dict[str, np.ndarray]) -> int:
        """Write stamps and slots of N samples into the first N rows of ``out`` (from :meth:`blank`), in
        place; returns N. See :meth:`rows`."""
        missing = set(self.slots) ^ set(columns)
        if missing:
            raise CdrLayoutError(f"columns {sorted(missing)} do not match the slots {sorted(self.slots)}")
        n = len(next(iter(columns.values()))) if columns else len(sec)
        if out.shape[0] < n or out.shape[1] != self.size:
            raise CdrLayoutError(f"buffer of shape {out.shape} cannot take {n} rows of {self.size} bytes")
        stamp = out[:n, STAMP_OFFSET:STAMP_OFFSET + 8].view("<u4")              # (n, 2): sec, nanosec
        stamp[:, 0] = np.asarray(sec, dtype=np.int64).astype("<i4").view("<u4")
        stamp[:, 1] = nanosec
        for name, offsets in self.slots.items():
            values = np.asarray(columns[name], dtype="<f8").reshape(n, -1)
            if values.shape[1] != len(offsets):
                raise CdrLayoutError(f"slot {name}: {values.shape[1]} columns for {len(offsets)} values")
            for j, at in enumerate(offsets):
                out[:n, at:at + 8].view("<f8")[:, 0] = values[:, j]
        return n
