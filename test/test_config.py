"""Configuration loader: the checked-in file loads, Table 1 is exact, and every kind of bad input is
refused with a ConfigError naming the key (config.py)."""
from __future__ import annotations

import pytest
import yaml

from excavator_ros.model.config import (CYLINDER_NAMES, ConfigError, ExcavatorConfig, default_config_path,
                                        default_urdf_path, load_config)

# Table 1 of the paper, the reference this test holds the configuration to (quoted, not copied geometry).
TABLE1 = {
    "boom": (7.682, 36420.0, 1.850e5),
    "stick": (5.334, 21310.0, 4.810e4),
    "bucket": (3.950, 40800.0, 4.567e4),
}
TABLE1_CAPACITY_M3 = 5.625


def test_checked_in_config_loads_and_keeps_table1():
    cfg = load_config()
    assert isinstance(cfg, ExcavatorConfig)
    for name, (length, mass, inertia) in TABLE1.items():
        link = getattr(cfg.links, name)
        assert (link.length_m, link.mass_kg, link.inertia_yy_kg_m2) == (length, mass, inertia)
    assert cfg.bucket.capacity_m3 == TABLE1_CAPACITY_M3
    assert cfg.soil.active_set is cfg.soil.sets[cfg.soil.active]
    assert [c.to.body for c in cfg.cylinders] == ["boom", "stick", "bucket"]


def test_default_paths_point_at_existing_files():
    assert default_config_path().is_file()
    assert default_urdf_path().is_file()


def test_env_variable_selects_the_config(tmp_path, monkeypatch):
    text = default_config_path().read_text()
    other = tmp_path / "other.yaml"
    other.write_text(text.replace("gravity_m_s2: 9.80665", "gravity_m_s2: 9.81"))
    monkeypatch.setenv("EXCAVATOR_ROS_CONFIG", str(other))
    assert default_config_path() == other
    assert load_config().gravity_m_s2 == 9.81


def test_ints_are_accepted_where_floats_are_wanted():
    cfg = load_config(overrides={"links.boom.mass_kg": 40000})
    assert isinstance(cfg.links.boom.mass_kg, float) and cfg.links.boom.mass_kg == 40000.0


def test_overrides_apply_before_validation():
    cfg = load_config(overrides={
        "links.boom.mass_kg": 40000.0,
        "soil.sets.table2.k_s_Pa": 10.0,
        "cylinders.boom_cylinder.from.xz_m": [2.4, 1.1],
        "digging.profiles.deep.face_length_m": 3.2,
    })
    assert cfg.links.boom.mass_kg == 40000.0
    assert cfg.soil.sets["table2"].k_s_Pa == 10.0
    assert cfg.cylinders.boom_cylinder.from_.xz_m == (2.4, 1.1)
    assert cfg.digging.profiles["deep"].face_length_m == 3.2
    assert "overrides" in cfg.source
    # the file itself is untouched
    assert load_config().links.boom.mass_kg == TABLE1["boom"][1]


def test_as_dict_round_trips_through_yaml(tmp_path):
    cfg = load_config()
    path = tmp_path / "copy.yaml"
    path.write_text(yaml.safe_dump(cfg.as_dict()))
    assert load_config(path) == cfg


@pytest.mark.parametrize("key, value, words", [
    ("cylinders.boom_cylinder.bore_m", -0.4, "must be > 0"),
    ("links.stick.mass_kg", 0.0, "must be > 0"),
    ("links.boom.inertia_yy_kg_m2", -1.0, "must be > 0"),
    ("links.boom.mass_kg", True, "must be a number"),
    ("links.boom.length_m", "7.682", "must be a number"),
    ("links.boom.length_m", float("nan"), "must be finite"),
    ("cylinders.stick_cylinder.count", 1.5, "must be an integer"),
    ("cylinders.stick_cylinder.count", 0, "must be >= 1"),
    ("cylinders.bucket_cylinder.rod_m", 0.5, "must be < bore_m"),
    ("cylinders.bucket_cylinder.max_length_m", 5.0, "must be > min_length_m"),
    ("cylinders.bucket_cylinder.max_length_m", 20.0, "must be <= 1.9"),
    ("cylinders.stick_cylinder.to.body", "arm", "must be one of"),
    ("cylinders.stick_cylinder.to.body", "bucket", "one end of stick_cylinder must be on the stick"),
    ("joints.boom_joint.upper_rad", -1.0, "must be > lower_rad"),
    ("material.density_kg_m3", -1800.0, "must be > 0"),
    ("muck_pile.face_angle_rad", 2.0, "must be in (0, pi/2)"),
    ("soil.sets.table2.k_p", 0.0, "must be > 0"),
    ("soil.sets.table2.mu", -0.1, "must be >= 0"),
    ("soil.active", "clay", "must name one of the soil sets"),
    ("bucket.capacity_m3", 0.0, "must be > 0"),
    ("digging.standard_profile", "steep", "must name one of the profiles"),
    ("digging.study_durations_s", [5.0, -1.0], "must be a non-empty list of numbers > 0"),
    ("base.boom_foot_xz_m", [1.2], "must be a list of 2 numbers"),
    ("links.boom", 3.0, "must be a mapping"),
])
def test_bad_values_name_the_key_and_value(key, value, words):
    with pytest.raises(ConfigError) as err:
        load_config(overrides={key: value})
    message = str(err.value)
    assert err.value.key.startswith(key)
    assert key in message and words in message


def test_example_message_format(tmp_path):
    text = default_config_path().read_text().replace("bore_m: 0.40", "bore_m: -0.4", 1)
    path = tmp_path / "excavator.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value).endswith("excavator.yaml: cylinders.boom_cylinder.bore_m = -0.4: must be > 0")


def test_unknown_key_in_file_is_rejected(tmp_path):
    text = default_config_path().read_text().replace("material:\n", "material:\n  colour_rgb: 1.0\n", 1)
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"material\.colour_rgb: unknown key"):
        load_config(path)


def test_missing_key_in_file_is_rejected(tmp_path):
    text = default_config_path().read_text()
    text = "\n".join(line for line in text.splitlines() if not line.strip().startswith("bench_height_m"))
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"muck_pile\.bench_height_m: missing required key"):
        load_config(path)


def test_missing_file_names_the_path(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match="nope.yaml.*not found"):
        load_config(missing)


def test_malformed_yaml_is_a_config_error(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("links: {boom: [1, 2\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_config(path)


@pytest.mark.parametrize("path", ["links.boom.colour", "links.arm.mass_kg", "nothing", "soil.sets.clay.k_p"])
def test_bad_override_path_is_rejected(path):
    with pytest.raises(ConfigError) as err:
        load_config(overrides={path: 1.0})
    assert path in str(err.value) and "unknown key path" in str(err.value)


def test_config_is_immutable():
    cfg = load_config()
    with pytest.raises(AttributeError):
        cfg.links.boom.mass_kg = 1.0  # type: ignore[misc]
    assert tuple(c for c in CYLINDER_NAMES) == ("boom_cylinder", "stick_cylinder", "bucket_cylinder")
