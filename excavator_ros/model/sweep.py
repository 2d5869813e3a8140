"""Parameter sweeps (issue 8), the pure part: the spec, its points and the evaluation of one point.

A sweep spec (YAML, see docs/studies.md) names parameters by dotted config key (any number of
config/excavator.yaml, e.g. ``links.boom.mass_kg``, ``soil.sets.table2.k_s_Pa``,
``digging.profiles.deep.face_length_m``) plus the two run inputs ``duration`` (s) and ``profile``
(deep / medium / shallow)::

    mode: grid                                   # every combination of the listed values
    parameters: {duration: [5, 7.5, 10], links.boom.mass_kg: [30000, 36420, 42000]}

    mode: random                                 # `samples` independent draws, reproducible by `seed`
    samples: 20
    seed: 1
    parameters: {soil.sets.table2.k_s_Pa: {low: 1, high: 100, log: true}, profile: [deep, shallow]}

    fixed: {digging.sample_rate_hz: 200.0}       # optional: the same value at every point

Each point is one run of the offline pipeline, :func:`excavator_ros.model.pipeline.run_dig` (path ->
displacement condition -> Alekseeva soil load, eq. (4) -> mixed condition -> power, eqs. (5)-(6)), on the
config loaded with the point's values as overrides. :func:`evaluate_point` returns one flat row: the
point's inputs, its identity (:func:`point_id`, a stable hash of its values) and the summary metrics
flattened to dotted names (``energy_J.total``, ``peak_power_W.boom_cylinder`` ...). A point whose values
the model rejects (ConfigError, ReachError, any ValueError) gets the error text in its ``error`` column
instead of metrics, so a sweep goes on past it.

Nothing here imports rclpy or Dask: the Dask runner (excavator_ros/cli/sweep.py) ships
:func:`evaluate_point` to its workers, and a serial loop over the same function gives the same rows.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from excavator_ros.model import heap
from excavator_ros.model.arm import Arm
from excavator_ros.model.config import default_config_path, load_config
from excavator_ros.model.pipeline import run_dig

#: Run inputs that are not config keys: they go to run_dig, not to load_config's overrides.
RUN_KEYS = ("duration", "profile")
MODES = ("grid", "random")
#: Columns every row carries besides its parameters and metrics.
ID_COLUMN = "point_id"
ERROR_COLUMN = "error"

#: A parameter value: a number, a string (e.g. a profile name) or a list of numbers (e.g. a mount [x, z]).
Value = bool | int | float | str | list[float]


class SpecError(ValueError):
    """A bad sweep spec; the message starts with the spec key at fault."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        super().__init__(f"{key}: {problem}")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: its points are fixed by the spec alone (grid order or seeded draws)."""

    mode: str
    parameters: Mapping[str, Any]          # grid: key -> values; random: key -> {low, high, log} | choices
    fixed: Mapping[str, Value]
    samples: int | None = None
    seed: int | None = None

    def swept_keys(self) -> tuple[str, ...]:
        """The swept parameter names, in spec order."""
        return tuple(self.parameters)

    def points(self) -> list[dict[str, Value]]:
        """Every point as {parameter: value}, the fixed values included (grid: row-major product)."""
        if self.mode == "grid":
            keys = tuple(self.parameters)
            combos = itertools.product(*(self.parameters[key] for key in keys))
            swept = [dict(zip(keys, combo)) for combo in combos]
        else:
            swept = _random_points(self.parameters, self.samples, self.seed)
        return [{**self.fixed, **point} for point in swept]

    def to_dict(self) -> dict[str, Any]:
        """The normalised spec (what a sweep folder records to recognise its own spec on a rerun)."""
        out: dict[str, Any] = {"mode": self.mode, "parameters": _plain(self.parameters), "fixed": dict(self.fixed)}
        if self.mode == "random":
            out.update(samples=self.samples, seed=self.seed)
        return out


def _plain(value: Any) -> Any:
    """Mappings and sequences as plain dicts and lists (for YAML/JSON)."""
    if isinstance(value, Mapping):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    return value


def _random_points(parameters: Mapping[str, Any], samples: int, seed: int) -> list[dict[str, Value]]:
    """`samples` draws; each parameter gets its own column of draws in spec order, from one seeded stream."""
    rng = np.random.default_rng(seed)
    columns: dict[str, list[Value]] = {}
    for key, rule in parameters.items():
        if isinstance(rule, list):
            picks = rng.integers(0, len(rule), size=samples)
            columns[key] = [rule[index] for index in picks]
        elif rule["log"]:
            draws = np.exp(rng.uniform(math.log(rule["low"]), math.log(rule["high"]), size=samples))
            columns[key] = draws.tolist()
        else:
            columns[key] = rng.uniform(rule["low"], rule["high"], size=samples).tolist()
    return [{key: column[index] for key, column in columns.items()} for index in range(samples)]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_value(value: Any) -> bool:
    """A number, string, boolean or non-empty list of numbers (config values that are [x, z] lists)."""
    if isinstance(value, list):
        return bool(value) and all(_is_number(item) for item in value)
    return isinstance(value, (bool, str)) or _is_number(value)


def _check_key(key: Any, where: str, known_keys: frozenset[str] | None) -> str:
    if not isinstance(key, str) or not key:
        raise SpecError(where, f"parameter name {key!r} is not a non-empty string")
    if key not in RUN_KEYS and known_keys is not None and key not in known_keys:
        raise SpecError(f"{where}.{key}", "not a config key (dotted path into config/excavator.yaml) "
                                          f"nor one of {', '.join(RUN_KEYS)}")
    return key


def _check_values(key: str, values: Any) -> list[Value]:
    if not isinstance(values, list) or not values:
        raise SpecError(key, f"expected a non-empty list of values, got {values!r}")
    for value in values:
        if not _is_value(value):
            raise SpecError(key, f"value {value!r} is not a finite number, string, boolean or list of numbers")
    if len({json.dumps(value) for value in values}) != len(values):
        raise SpecError(key, f"repeated value in {values!r}")
    return list(values)


def _check_range(key: str, rule: Any) -> dict[str, Any] | list[Value]:
    if isinstance(rule, list):
        return _check_values(key, rule)
    if not isinstance(rule, Mapping):
        raise SpecError(key, f"expected {{low: .., high: ..}} or a list of choices, got {rule!r}")
    unknown = set(rule) - {"low", "high", "log"}
    if unknown:
        raise SpecError(f"{key}.{sorted(unknown)[0]}", "unknown field (expected low, high, log)")
    for bound in ("low", "high"):
        if bound not in rule:
            raise SpecError(f"{key}.{bound}", "missing")
        if not _is_number(rule[bound]):
            raise SpecError(f"{key}.{bound}", f"{rule[bound]!r} is not a finite number")
    if not rule["low"] < rule["high"]:
        raise SpecError(key, f"low {rule['low']!r} must be less than high {rule['high']!r}")
    log = rule.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{key}.log", f"{log!r} is not true or false")
    if log and rule["low"] <= 0:
        raise SpecError(f"{key}.low", f"{rule['low']!r} must be positive for a log range")
    return {"low": float(rule["low"]), "high": float(rule["high"]), "log": log}


def _check_count(key: str, value: Any, minimum: int) -> int:
    if value is None:
        raise SpecError(key, f"missing (an integer >= {minimum}, required for mode: random)")
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SpecError(key, f"{value!r} is not an integer >= {minimum}")
    return value


def parse_spec(raw: Any, known_keys: frozenset[str] | None = None) -> SweepSpec:
    """Validate a spec (the YAML's mapping); :class:`SpecError` names the first bad key.

    ``known_keys``: the dotted keys a point may set (:func:`config_keys`); None skips that check.
    """
    if not isinstance(raw, Mapping):
        raise SpecError("spec", f"expected a mapping with mode and parameters, got {type(raw).__name__}")
    unknown = set(raw) - {"mode", "parameters", "fixed", "samples", "seed"}
    if unknown:
        raise SpecError(str(sorted(unknown)[0]), "unknown spec field (expected mode, parameters, fixed, "
                                                 "samples, seed)")
    mode = raw.get("mode")
    if mode not in MODES:
        raise SpecError("mode", f"{mode!r} is not one of {', '.join(MODES)}")
    parameters = raw.get("parameters")
    if not isinstance(parameters, Mapping) or not parameters:
        raise SpecError("parameters", f"expected a non-empty mapping of parameter -> values, got {parameters!r}")
    fixed = raw.get("fixed") or {}
    if not isinstance(fixed, Mapping):
        raise SpecError("fixed", f"expected a mapping of parameter -> value, got {fixed!r}")
    for key, value in fixed.items():
        _check_key(key, "fixed", known_keys)
        if not _is_value(value):
            raise SpecError(f"fixed.{key}", f"{value!r} is not a finite number, string, boolean or list of numbers")
        if key in parameters:
            raise SpecError(f"fixed.{key}", "also a swept parameter")
    for key in parameters:
        _check_key(key, "parameters", known_keys)
    if mode == "grid":
        for field in ("samples", "seed"):
            if field in raw:
                raise SpecError(field, "only for mode: random")
        checked = {key: _check_values(f"parameters.{key}", values) for key, values in parameters.items()}
        return SweepSpec(mode="grid", parameters=checked, fixed=dict(fixed))
    samples = _check_count("samples", raw.get("samples"), 1)
    seed = _check_count("seed", raw.get("seed"), 0)
    checked = {key: _check_range(f"parameters.{key}", rule) for key, rule in parameters.items()}
    return SweepSpec(mode="random", parameters=checked, fixed=dict(fixed), samples=samples, seed=seed)


def config_keys(config_path: str | Path | None = None) -> frozenset[str]:
    """Every dotted key of the config file that holds a number, string or list (the keys a sweep may set)."""
    with open(config_path or default_config_path(), encoding="utf-8") as stream:
        raw = yaml.safe_load(stream)

    def walk(node: Any, prefix: str) -> list[str]:
        if isinstance(node, Mapping):
            return [key for name, child in node.items() for key in walk(child, f"{prefix}{name}.")]
        return [prefix[:-1]]

    return frozenset(walk(raw, ""))


def point_id(point: Mapping[str, Value]) -> str:
    """A stable identity of a point: SHA-256 of its values as canonical JSON (sorted keys), 16 hex digits."""
    canonical = json.dumps(dict(point), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:16]


def flatten(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested summary as {dotted.name: scalar}; sequences become name.0, name.1 ..."""
    flat: dict[str, Any] = {}
    for name, value in summary.items():
        key = f"{prefix}{name}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{key}."))
        elif isinstance(value, (list, tuple, np.ndarray)):
            flat.update(flatten({str(index): item for index, item in enumerate(value)}, f"{key}."))
        elif isinstance(value, np.generic):
            flat[key] = value.item()
        else:
            flat[key] = value
    return flat


@lru_cache(maxsize=8)
def _cached_arm(config_path: str, config_digest: str, overrides_json: str) -> Arm:
    cfg = load_config(config_path, overrides=json.loads(overrides_json))
    return Arm.from_config(cfg)


def _arm(config_path: str | Path | None, overrides: Mapping[str, Value]) -> Arm:
    """The Arm of the config with ``overrides``, built once per process for points that share their config
    values (keyed by the file's content too, so a long-lived worker never reuses an edited file's Arm)."""
    path = Path(config_path) if config_path is not None else default_config_path()
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        digest = ""                                   # load_config names the unreadable file
    return _cached_arm(str(path), digest, json.dumps(dict(overrides), sort_keys=True))


def evaluate_point(point: Mapping[str, Value], config_path: str | Path | None = None) -> dict[str, Any]:
    """One sweep row: the point's values, ``point_id``, ``error`` ("" on success) and the flat summary."""
    heap.keep_heap()                  # idempotent: sweep workers are processes of their own (model/heap.py)
    row: dict[str, Any] = {ID_COLUMN: point_id(point), **point}
    overrides = {key: value for key, value in point.items() if key not in RUN_KEYS}
    try:
        arm = _arm(config_path, overrides)
        digging = arm.cfg.digging
        result = run_dig(arm, profile=point.get("profile", digging.standard_profile),
                         duration=float(point.get("duration", digging.standard_duration_s)))
        metrics = flatten(result.summary())
    except ValueError as exc:                     # ConfigError, ReachError, PathError: the point is bad
        row[ERROR_COLUMN] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        return row
    row[ERROR_COLUMN] = ""
    row.update({key: value for key, value in metrics.items() if key not in row})
    return row


def serial_rows(points: Sequence[Mapping[str, Value]], config_path: str | Path | None = None
                ) -> list[dict[str, Any]]:
    """The rows of ``points`` computed one after the other in this process (the reference for Dask)."""
    return [evaluate_point(point, config_path) for point in points]
