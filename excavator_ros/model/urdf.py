"""URDF of the excavator front end, generated from the configuration; Pinocchio models from URDF.

The kinematic tree is the paper's chain of frames (eqs. 7-9): base_link (the paper's A-X1Y1Z1, moved to
ground level under the slew centre) -> boom_joint at the boom foot A -> boom -> stick_joint at B = (l1, 0, 0)
-> stick -> bucket_joint at C = (l2, 0, 0) -> bucket -> fixed bucket_tip_joint at (l3, 0, 0) -> bucket_tip.
Every revolute joint turns about (0, -1, 0), so a positive angle turns x toward z: the paper's (x, y)
plane is our (x, z) plane and its counter-clockwise angles are our positive angles.

Inertials carry Table 1: the mass and the moment of inertia about the centre of mass around the joint
axis (i_yy). The out-of-plane moments do not enter the planar dynamics; i_xx = 0.1 i_yy and i_zz = i_yy
keep the tensor physical (triangle inequality) for Pinocchio and MuJoCo.

The visual geometry is for display only (RViz, Foxglove): a box per link along its pin line, sized in
proportion to the link, and a box for the upper structure under the boom foot.

Floats are written with ``repr`` so that regenerating the file is byte-identical.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Union

import pinocchio

from .config import JOINT_NAMES, LINK_NAMES, ExcavatorConfig

#: Display proportions (visual geometry only, no effect on the model).
VISUAL_SECTION_PER_LENGTH = 0.1   # box height and thickness of a link, per metre of link length
I_XX_PER_I_YY = 0.1               # slender links: i_xx = 0.1 i_yy (see module docstring)

TIP_LINK = "bucket_tip"
TIP_JOINT = "bucket_tip_joint"
BASE_LINK = "base_link"

_COLOURS = {  # name -> rgba (display only)
    "body_yellow": (0.95, 0.75, 0.1, 1.0),
    "steel_grey": (0.35, 0.35, 0.38, 1.0),
}


def _num(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_num(x) for x in xs)


def _box_visual(centre_x: float, centre_z: float, size: tuple, colour: str) -> list:
    return [
        "    <visual>",
        f'      <origin xyz="{_vec(centre_x, 0.0, centre_z)}" rpy="0.0 0.0 0.0"/>',
        f'      <geometry><box size="{_vec(*size)}"/></geometry>',
        f'      <material name="{colour}"/>',
        "    </visual>",
    ]


def _link_block(cfg: ExcavatorConfig, name: str) -> list:
    link = getattr(cfg.links, name)
    iyy = link.inertia_yy_kg_m2
    section = VISUAL_SECTION_PER_LENGTH * link.length_m
    width = cfg.bucket.width_m if name == "bucket" else section
    return [
        f'  <link name="{name}">',
        "    <inertial>",
        f'      <origin xyz="{_vec(link.com_xz_m[0], 0.0, link.com_xz_m[1])}" rpy="0.0 0.0 0.0"/>',
        f'      <mass value="{_num(link.mass_kg)}"/>',
        f'      <inertia ixx="{_num(I_XX_PER_I_YY * iyy)}" ixy="0.0" ixz="0.0" iyy="{_num(iyy)}" iyz="0.0"'
        f' izz="{_num(iyy)}"/>',
        "    </inertial>",
        *_box_visual(0.5 * link.length_m, 0.0, (link.length_m, width, section),
                     "steel_grey" if name == "bucket" else "body_yellow"),
        "  </link>",
    ]


def _joint_block(cfg: ExcavatorConfig, joint: str, parent: str, child: str, xz: tuple) -> list:
    lim = getattr(cfg.joints, joint)
    return [
        f'  <joint name="{joint}" type="revolute">',
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        f'    <origin xyz="{_vec(xz[0], 0.0, xz[1])}" rpy="0.0 0.0 0.0"/>',
        '    <axis xyz="0 -1 0"/>',
        f'    <limit lower="{_num(lim.lower_rad)}" upper="{_num(lim.upper_rad)}"'
        f' effort="{_num(lim.effort_N_m)}" velocity="{_num(lim.velocity_rad_s)}"/>',
        "  </joint>",
    ]


def urdf_from_config(cfg: ExcavatorConfig) -> str:
    """URDF text of base_link, boom, stick, bucket and bucket_tip from the configuration."""
    foot_x, foot_z = cfg.base.boom_foot_xz_m
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- GENERATED from {Path(cfg.source).name if cfg.source else 'the configuration'} by"
        " excavator_ros.model.urdf (`excavator urdf`). Do not edit: edit config/excavator.yaml. -->",
        '<robot name="excavator">',
    ]
    lines += [f'  <material name="{n}"><color rgba="{_vec(*rgba)}"/></material>' for n, rgba in _COLOURS.items()]
    lines += [f'  <link name="{BASE_LINK}">',
              *_box_visual(0.0, 0.5 * foot_z, (2.0 * foot_z, cfg.bucket.width_m, foot_z), "body_yellow"),
              "  </link>"]
    parents = (BASE_LINK,) + LINK_NAMES[:-1]
    origins = ((foot_x, foot_z), (cfg.links.boom.length_m, 0.0), (cfg.links.stick.length_m, 0.0))
    for joint, parent, child, xz in zip(JOINT_NAMES, parents, LINK_NAMES, origins):
        lines += _link_block(cfg, child)
        lines += _joint_block(cfg, joint, parent, child, xz)
    lines += [
        f'  <link name="{TIP_LINK}"/>',
        f'  <joint name="{TIP_JOINT}" type="fixed">',
        '    <parent link="bucket"/>',
        f'    <child link="{TIP_LINK}"/>',
        f'    <origin xyz="{_vec(cfg.links.bucket.length_m, 0.0, 0.0)}" rpy="0.0 0.0 0.0"/>',
        "  </joint>",
        "</robot>",
    ]
    return "\n".join(lines) + "\n"


def write_urdf(cfg: ExcavatorConfig, path: Union[str, os.PathLike]) -> Path:
    """Write :func:`urdf_from_config` to ``path`` (parent directories created); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(urdf_from_config(cfg), encoding="utf-8")
    return out


def is_urdf_text(urdf_text_or_path: Union[str, os.PathLike]) -> bool:
    """True when the argument is URDF/XML text rather than a file path."""
    return isinstance(urdf_text_or_path, str) and urdf_text_or_path.lstrip().startswith("<")


def read_urdf_text(urdf_text_or_path: Union[str, os.PathLike]) -> str:
    """The URDF text itself, reading the file when given a path (ValueError naming a missing file)."""
    if is_urdf_text(urdf_text_or_path):
        return str(urdf_text_or_path)
    path = Path(urdf_text_or_path)
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"URDF {path}: cannot read file: {exc.strerror or exc}") from None


def build_model(urdf_text_or_path: Union[str, os.PathLike]) -> pinocchio.Model:
    """Pinocchio model (fixed base) from URDF text or a URDF file; ValueError naming the problem."""
    text = read_urdf_text(urdf_text_or_path)
    where = "URDF text" if is_urdf_text(urdf_text_or_path) else f"URDF {urdf_text_or_path}"
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"{where}: malformed XML: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"{where}: root element is <{root.tag}>, expected <robot>")
    try:
        return pinocchio.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"{where}: Pinocchio cannot build a model: {exc}") from None
