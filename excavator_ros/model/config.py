"""Load and validate ``config/excavator.yaml`` into frozen dataclasses.

Every number of the virtual excavator lives once in the YAML file: Table 1 of the paper (link lengths,
masses, inertias about the centre of mass, bucket capacity), Table 2 (Alekseeva soil data of eq. (4)),
and the choices the paper leaves open (cylinder mounts of eqs. (13)-(15), strokes, centres of mass, the
50 deg muck pile of section 3.1, the digging profiles of Figures 7 and 11). This module turns that file
into an immutable :class:`ExcavatorConfig` and refuses anything it cannot trust: a wrong type, a value
outside its physical range, an unknown or missing key. Each refusal is a :class:`ConfigError` whose
message names the file, the dotted key path, the value and what is wrong, e.g.::

    config/excavator.yaml: cylinders.boom_cylinder.bore_m = -0.4: must be > 0

``overrides`` (dotted key path -> value) are applied to the raw YAML before validation, so parameter
sweeps go through exactly the same checks as the file.
"""
from __future__ import annotations

import copy
import math
import os
import re
import sys
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Tuple

import yaml

PACKAGE_NAME = "excavator_ros"
CONFIG_ENV = "EXCAVATOR_ROS_CONFIG"
URDF_ENV = "EXCAVATOR_ROS_URDF"
SCHEMA_VERSION = 1

#: Bodies a cylinder can be mounted on, in kinematic-chain order (base_link first).
BODY_NAMES = ("base", "boom", "stick", "bucket")
#: The three cylinders, in joint order: cylinder i drives joint i (the paper's c1, c2, c3).
CYLINDER_NAMES = ("boom_cylinder", "stick_cylinder", "bucket_cylinder")
JOINT_NAMES = ("boom_joint", "stick_joint", "bucket_joint")
LINK_NAMES = ("boom", "stick", "bucket")

#: Telescoping rams: the extended pin-to-pin length is at most this multiple of the retracted one.
MAX_STROKE_RATIO = 1.9

XZ = Tuple[float, float]


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """Safe loader (libyaml when available) that also reads YAML 1.2 floats such as ``1.850e5``
    (YAML 1.1 wants ``1.850e+5``) and refuses a key given twice in one mapping (PyYAML would silently
    keep the last value, so a pasted duplicate would override a number unseen)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, typing.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"duplicated key {key!r}",
                                                        key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type, out of range or unknown.

    Attributes: ``key`` (dotted key path), ``value`` (the offending value, or None), ``source``.
    """

    def __init__(self, source: str, key: str, problem: str, value: Any = None, show_value: bool = True):
        self.source, self.key, self.value = source, key, value
        shown = f" = {value!r}" if show_value else ""
        where = f"{key}{shown}: " if key else ""
        super().__init__(f"{source}: {where}{problem}")


# ---------------------------------------------------------------------------------------------- checks
Check = Callable[[Any], Optional[str]]


def _positive(v: float) -> Optional[str]:
    return None if v > 0 else "must be > 0"


def _non_negative(v: float) -> Optional[str]:
    return None if v >= 0 else "must be >= 0"


def _friction_coefficient(v: float) -> Optional[str]:
    """A soil-steel friction coefficient: 0 <= mu <= 1."""
    return _non_negative(v) or (None if v <= 1.0 else "must be <= 1 (a soil-steel friction coefficient)")


def _open_interval(lo: float, hi: float, text: str) -> Check:
    return lambda v: None if lo < v < hi else f"must be in {text}"


def _all_positive(v: tuple) -> Optional[str]:
    return None if v and all(x > 0 for x in v) else "must be a non-empty list of numbers > 0"


def _one_of(options: tuple) -> Check:
    return lambda v: None if v in options else f"must be one of {', '.join(options)}"


def _spec(check: Optional[Check] = None, key: Optional[str] = None) -> Any:
    """A dataclass field read from the YAML key ``key`` (default: the field name), checked by ``check``."""
    return field(metadata={"check": check, "key": key})


# ------------------------------------------------------------------------------------------ dataclasses
@dataclass(frozen=True)
class BaseConfig:
    boom_foot_xz_m: XZ = _spec()


@dataclass(frozen=True)
class LinkConfig:
    length_m: float = _spec(_positive)
    mass_kg: float = _spec(_positive)
    inertia_yy_kg_m2: float = _spec(_positive)
    com_xz_m: XZ = _spec()


@dataclass(frozen=True)
class LinksConfig:
    boom: LinkConfig = _spec()
    stick: LinkConfig = _spec()
    bucket: LinkConfig = _spec()


@dataclass(frozen=True)
class JointConfig:
    lower_rad: float = _spec()
    upper_rad: float = _spec()
    velocity_rad_s: float = _spec(_positive)
    effort_N_m: float = _spec(_positive)

    def _cross_checks(self) -> list:
        out = []
        if not self.lower_rad < self.upper_rad:
            out.append(("upper_rad", self.upper_rad, f"must be > lower_rad = {self.lower_rad!r}"))
        elif self.upper_rad - self.lower_rad >= 2.0 * math.pi:
            out.append(("upper_rad", self.upper_rad, "upper_rad - lower_rad must be < 2 pi"))
        return out


@dataclass(frozen=True)
class JointsConfig:
    boom_joint: JointConfig = _spec()
    stick_joint: JointConfig = _spec()
    bucket_joint: JointConfig = _spec()


@dataclass(frozen=True)
class MountConfig:
    body: str = _spec(_one_of(BODY_NAMES))
    xz_m: XZ = _spec()


@dataclass(frozen=True)
class CylinderConfig:
    from_: MountConfig = _spec(key="from")
    to: MountConfig = _spec()
    min_length_m: float = _spec(_positive)
    max_length_m: float = _spec(_positive)
    bore_m: float = _spec(_positive)
    rod_m: float = _spec(_positive)
    count: int = _spec(lambda v: None if v >= 1 else "must be >= 1")

    def _cross_checks(self) -> list:
        out = []
        if not self.rod_m < self.bore_m:
            out.append(("rod_m", self.rod_m, f"must be < bore_m = {self.bore_m!r}"))
        if not self.min_length_m < self.max_length_m:
            out.append(("max_length_m", self.max_length_m, f"must be > min_length_m = {self.min_length_m!r}"))
        elif self.max_length_m > MAX_STROKE_RATIO * self.min_length_m:
            out.append(("max_length_m", self.max_length_m,
                        f"must be <= {MAX_STROKE_RATIO} * min_length_m = {MAX_STROKE_RATIO * self.min_length_m:.6g}"))
        if self.from_.body == self.to.body:
            out.append(("to.body", self.to.body, "must differ from from.body"))
        return out

    @property
    def bodies(self) -> Tuple[str, str]:
        return self.from_.body, self.to.body


@dataclass(frozen=True)
class CylindersConfig:
    boom_cylinder: CylinderConfig = _spec()
    stick_cylinder: CylinderConfig = _spec()
    bucket_cylinder: CylinderConfig = _spec()

    def _cross_checks(self) -> list:
        """Cylinder i must drive joint i: the later of its two bodies is link i (closed-form inverse)."""
        out = []
        for name, link in zip(CYLINDER_NAMES, LINK_NAMES):
            cyl: CylinderConfig = getattr(self, name)
            if cyl.from_.body == cyl.to.body:
                continue
            later = max(cyl.bodies, key=BODY_NAMES.index)
            if later != link:
                key = "to.body" if cyl.to.body == later else "from.body"
                out.append((f"{name}.{key}", later,
                            f"one end of {name} must be on the {link} and the other on a body before it"))
        return out

    def __iter__(self):
        return iter(getattr(self, name) for name in CYLINDER_NAMES)


@dataclass(frozen=True)
class BucketConfig:
    capacity_m3: float = _spec(_positive)
    width_m: float = _spec(_positive)
    bottom_angle_rad: float = _spec(_open_interval(-math.pi / 2, math.pi / 2, "(-pi/2, pi/2)"))
    payload_centroid_xz_m: XZ = _spec()


@dataclass(frozen=True)
class MaterialConfig:
    density_kg_m3: float = _spec(_positive)


@dataclass(frozen=True)
class SoilSet:
    """Alekseeva coefficients of eq. (4)."""
    k_p: float = _spec(_positive)
    k_s_Pa: float = _spec(_non_negative)
    mu: float = _spec(_friction_coefficient)
    N_N: float = _spec(_non_negative)
    epsilon_N_m3: float = _spec(_non_negative)


@dataclass(frozen=True)
class SoilConfig:
    active: str = _spec()
    sets: typing.Dict[str, SoilSet] = _spec()

    def _cross_checks(self) -> list:
        if self.active not in self.sets:
            return [("active", self.active, f"must name one of the soil sets: {', '.join(self.sets)}")]
        return []

    @property
    def active_set(self) -> SoilSet:
        """The soil data set named by ``active``."""
        return self.sets[self.active]


@dataclass(frozen=True)
class MuckPileConfig:
    toe_xz_m: XZ = _spec()
    face_angle_rad: float = _spec(_open_interval(0.0, math.pi / 2, "(0, pi/2)"))
    bench_height_m: float = _spec(_positive)
    contact_tolerance_m: float = _spec(_non_negative)


@dataclass(frozen=True)
class ProfileConfig:
    face_length_m: float = _spec(_positive)
    pitch_start_rad: float = _spec()
    pitch_end_rad: float = _spec()


@dataclass(frozen=True)
class DiggingConfig:
    standard_duration_s: float = _spec(_positive)
    study_durations_s: Tuple[float, ...] = _spec(_all_positive)
    standard_profile: str = _spec()
    sample_rate_hz: float = _spec(_positive)
    #: The longest path and the most samples one run may have (trajectories.sample_times refuses more).
    max_duration_s: float = _spec(_positive)
    max_samples: int = _spec(lambda v: None if v >= 2 else "must be >= 2 (a path has two ends)")
    profiles: typing.Dict[str, ProfileConfig] = _spec()

    def _cross_checks(self) -> list:
        out = []
        if self.standard_profile not in self.profiles:
            out.append(("standard_profile", self.standard_profile,
                        f"must name one of the profiles: {', '.join(self.profiles)}"))
        limit = f"must be <= max_duration_s = {self.max_duration_s!r}"
        if self.standard_duration_s > self.max_duration_s:
            out.append(("standard_duration_s", self.standard_duration_s, limit))
        out += [(f"study_durations_s[{i}]", d, limit) for i, d in enumerate(self.study_durations_s)
                if d > self.max_duration_s]
        return out


@dataclass(frozen=True)
class ExcavatorConfig:
    schema_version: int = _spec(lambda v: None if v == SCHEMA_VERSION else f"must be {SCHEMA_VERSION}")
    gravity_m_s2: float = _spec(_positive)
    base: BaseConfig = _spec()
    links: LinksConfig = _spec()
    joints: JointsConfig = _spec()
    cylinders: CylindersConfig = _spec()
    bucket: BucketConfig = _spec()
    material: MaterialConfig = _spec()
    soil: SoilConfig = _spec()
    muck_pile: MuckPileConfig = _spec()
    digging: DiggingConfig = _spec()
    #: Where the numbers came from (file path, plus " (with overrides)" when overridden).
    source: str = field(default="", compare=False, metadata={"derived": True})

    def as_dict(self) -> dict:
        """The configuration as plain YAML data (the file's keys), e.g. for run summaries."""
        return _to_plain(self)


# ------------------------------------------------------------------------------------------- building
def _yaml_key(f) -> str:
    return f.metadata.get("key") or f.name


def _config_fields(cls) -> list:
    return [f for f in fields(cls) if not f.metadata.get("derived")]


def _to_plain(obj: Any) -> Any:
    if is_dataclass(obj):
        return {_yaml_key(f): _to_plain(getattr(obj, f.name)) for f in _config_fields(obj)}
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


class _Builder:
    """Converts raw YAML data into the dataclasses, raising ConfigError with the key path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, problem: str, value: Any = None, show_value: bool = True) -> ConfigError:
        return ConfigError(self.source, key, problem, value, show_value)

    def number(self, raw: Any, key: str) -> float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise self.fail(key, "must be a number", raw)
        if not math.isfinite(raw):
            raise self.fail(key, "must be finite", raw)
        return float(raw)

    def convert(self, hint: Any, raw: Any, key: str) -> Any:
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        if is_dataclass(hint):
            return self.dataclass(hint, raw, key)
        if hint is float:
            return self.number(raw, key)
        if hint is int:
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise self.fail(key, "must be an integer", raw)
            return raw
        if hint is str:
            if not isinstance(raw, str):
                raise self.fail(key, "must be a string", raw)
            return raw
        if origin is tuple:
            if not isinstance(raw, (list, tuple)):
                raise self.fail(key, "must be a list of numbers", raw)
            if args[-1] is not Ellipsis and len(raw) != len(args):
                raise self.fail(key, f"must be a list of {len(args)} numbers", raw)
            return tuple(self.number(v, f"{key}[{i}]") for i, v in enumerate(raw))
        if origin is dict:
            if not isinstance(raw, dict) or not raw:
                raise self.fail(key, "must be a non-empty mapping", raw)
            out = {}
            for name, sub in raw.items():
                if not isinstance(name, str):
                    raise self.fail(key, "names must be strings", name)
                out[name] = self.convert(args[1], sub, f"{key}.{name}")
            return out
        raise TypeError(f"unsupported config field type {hint!r}")  # programming error, not bad input

    def dataclass(self, cls: type, raw: Any, key: str) -> Any:
        if not isinstance(raw, dict):
            raise self.fail(key or "(top level)", "must be a mapping", raw)
        prefix = f"{key}." if key else ""
        specs = {_yaml_key(f): f for f in _config_fields(cls)}
        for name in raw:
            if name not in specs:
                raise self.fail(f"{prefix}{name}", f"unknown key (expected one of: {', '.join(specs)})",
                                show_value=False)
        hints = typing.get_type_hints(cls)
        values = {}
        for name, f in specs.items():
            if name not in raw:
                raise self.fail(f"{prefix}{name}", "missing required key", show_value=False)
            value = self.convert(hints[f.name], raw[name], f"{prefix}{name}")
            check = f.metadata.get("check")
            problem = check(value) if check else None
            if problem:
                raise self.fail(f"{prefix}{name}", problem, raw[name])
            values[f.name] = value
        obj = cls(**values)
        for sub, value, problem in getattr(obj, "_cross_checks", lambda: [])():
            raise self.fail(f"{prefix}{sub}", problem, value)
        return obj


def _display_path(path: Path) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:  # different drive (Windows)
        return str(path)
    return str(path) if rel.startswith("..") else rel


def _apply_overrides(raw: dict, overrides: Mapping[str, Any], source: str) -> None:
    for dotted, value in overrides.items():
        parts = str(dotted).split(".")
        node = raw
        for depth, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                where = ".".join(parts[:depth + 1])
                raise ConfigError(source, f"override {dotted}", f"unknown key path (no {where!r})",
                                  show_value=False)
            if depth == len(parts) - 1:
                node[part] = copy.deepcopy(value)
            else:
                node = node[part]


def load_config(path: Optional[os.PathLike | str] = None,
                overrides: Optional[Mapping[str, Any]] = None) -> ExcavatorConfig:
    """Read, override and validate the YAML configuration (default: :func:`default_config_path`)."""
    cfg_path = Path(path) if path is not None else default_config_path()
    shown = _display_path(cfg_path)
    try:
        text = cfg_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(shown, "", "config file not found") from None
    except OSError as exc:
        raise ConfigError(shown, "", f"cannot read config file: {exc.strerror or exc}") from None
    try:
        raw = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(shown, "", " ".join(f"malformed YAML{where}: {problem}".split())) from None
    source = shown
    if overrides:
        if not isinstance(raw, dict):
            raise ConfigError(shown, "", "must be a mapping at the top level", raw, show_value=False)
        source = f"{shown} (with overrides)"
        _apply_overrides(raw, overrides, source)
    cfg = _Builder(source).dataclass(ExcavatorConfig, raw, "")
    object.__setattr__(cfg, "source", source)
    return cfg


# -------------------------------------------------------------------------------------- default paths
def find_data_file(env: str, subdir: str, filename: str) -> Path:
    """Where the package's data file ``<subdir>/<filename>`` is: the path in the environment variable
    ``env`` when set, else the first that exists of the ament share dir, ``<sys.prefix>/share/<pkg>`` and
    the source tree (the source-tree path when none exists, so the caller's error names it)."""
    explicit = os.environ.get(env)
    if explicit:
        return Path(explicit)
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        try:
            candidates.append(Path(get_package_share_directory(PACKAGE_NAME)) / subdir / filename)
        except (LookupError, ValueError, OSError):  # not registered, or no AMENT_PREFIX_PATH
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / "share" / PACKAGE_NAME / subdir / filename)
    source_tree = Path(__file__).resolve().parents[2] / subdir / filename
    candidates.append(source_tree)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    return source_tree


def default_config_path() -> Path:
    """Where config/excavator.yaml is: $EXCAVATOR_ROS_CONFIG, ament share, sys.prefix share, source tree."""
    return find_data_file(CONFIG_ENV, "config", "excavator.yaml")


def default_urdf_path() -> Path:
    """Where urdf/excavator.urdf is: $EXCAVATOR_ROS_URDF, ament share, sys.prefix share, source tree."""
    return find_data_file(URDF_ENV, "urdf", "excavator.urdf")


