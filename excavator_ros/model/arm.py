"""The Arm: the one object every model function takes.

An :class:`Arm` joins the configuration (cylinder mounts and strokes, soil, paths...) with the rigid-body
description of the front end (boom, stick, bucket) held by a Pinocchio model built from a URDF. The
rigid-body numbers the kinematics use (link lengths l1, l2, l3 of eqs. 7-12, the boom foot A, centres of
mass, masses, inertias about the centre of mass, joint limits) are read back from the Pinocchio model,
so that a user URDF given to :meth:`Arm.from_urdf` drives kinematics and dynamics consistently.

The URDF must be planar in the sense of the paper: the joints ``boom_joint``, ``stick_joint`` and
``bucket_joint`` are revolute about (0, -1, 0) (an axis (0, +1, 0) is accepted and normalised to
(0, -1, 0) with its limits mirrored, which describes the same mechanism), their origins do not rotate,
B = (l1, 0, 0) in the boom frame, C = (l2, 0, 0) in the stick frame and the ``bucket_tip`` frame is at
(l3, 0, 0) in the bucket frame (footnote 1 of Table 1).

``Arm.data`` is created once with the model and reused by every Pinocchio call (never re-create it).
An Arm pickles as (URDF text, configuration) and rebuilds itself on unpickling (parameter sweeps).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from typing import Tuple, Union

import numpy as np
import pinocchio

from .config import CYLINDER_NAMES, JOINT_NAMES, LINK_NAMES, CylinderConfig, ExcavatorConfig
from .urdf import TIP_LINK, build_model, is_urdf_text, read_urdf_text, urdf_from_config

#: Tolerance (m, and unit-vector components) for "planar" URDF checks: floating-point noise only.
PLANAR_TOLERANCE = 1e-9


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def _normalise_axes(text: str, where: str) -> str:
    """Rewrite joints about (0, +1, 0) as joints about (0, -1, 0) with mirrored limits (same mechanism)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"{where}: malformed XML: {exc}") from None
    changed = False
    for joint in root.iter("joint"):
        if joint.get("name") not in JOINT_NAMES:
            continue
        axis = joint.find("axis")
        if axis is None:
            continue  # URDF default axis (1, 0, 0): rejected later as non-planar
        try:
            xyz = np.array([float(v) for v in axis.get("xyz", "1 0 0").split()])
        except ValueError:
            raise ValueError(f"{where}: joint {joint.get('name')!r} axis xyz={axis.get('xyz')!r} is not "
                             f"three numbers") from None
        if xyz.shape == (3,) and np.allclose(xyz, [0.0, 1.0, 0.0], atol=PLANAR_TOLERANCE, rtol=0.0):
            axis.set("xyz", "0 -1 0")
            limit = joint.find("limit")
            if limit is not None and limit.get("lower") is not None and limit.get("upper") is not None:
                lower, upper = float(limit.get("lower")), float(limit.get("upper"))
                limit.set("lower", repr(-upper))
                limit.set("upper", repr(-lower))
            changed = True
    return ET.tostring(root, encoding="unicode") if changed else text


class Arm:
    """Geometry + Pinocchio model/data of the excavator front end. Build with from_config / from_urdf.

    Attributes (read-only numpy arrays):
      cfg, urdf_text, model, data,
      lengths (3,) = (l1, l2, l3), boom_foot (2,) = A [x, z] in base_link,
      joint_names, cylinder_names, cylinder_specs (the CylinderConfig of each, in order),
      joint_lower (3,), joint_upper (3,), masses (3,), coms (3, 2) [x, z] in each link frame,
      inertias_yy (3,) about the centre of mass around the joint axis,
      joint_ids (3,) Pinocchio joint ids, tip_frame_id, link_frame_ids (3,) Pinocchio body-frame ids.
    """

    joint_names: Tuple[str, str, str] = JOINT_NAMES
    cylinder_names: Tuple[str, str, str] = CYLINDER_NAMES
    link_names: Tuple[str, str, str] = LINK_NAMES

    def __init__(self, cfg: ExcavatorConfig, urdf_text: str, where: str = "URDF"):
        self.cfg = cfg
        self.urdf_text = _normalise_axes(urdf_text, where)
        self.model = build_model(self.urdf_text)
        self.model.gravity = pinocchio.Motion(np.array([0.0, 0.0, -cfg.gravity_m_s2]), np.zeros(3))
        self.data = self.model.createData()
        self.cylinder_specs: Tuple[CylinderConfig, ...] = tuple(getattr(cfg.cylinders, n) for n in CYLINDER_NAMES)
        self._read_model(where)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_config(cls, cfg: ExcavatorConfig) -> "Arm":
        """Arm whose URDF is generated from ``cfg`` (:func:`urdf.urdf_from_config`)."""
        return cls(cfg, urdf_from_config(cfg), "URDF generated from the configuration")

    @classmethod
    def from_urdf(cls, urdf_text_or_path: Union[str, os.PathLike], cfg: ExcavatorConfig) -> "Arm":
        """Arm whose rigid bodies come from a URDF (text or file); cylinders, soil, paths from ``cfg``."""
        where = "URDF text" if is_urdf_text(urdf_text_or_path) else f"URDF {urdf_text_or_path}"
        return cls(cfg, read_urdf_text(urdf_text_or_path), where)

    def __reduce__(self):
        return (Arm, (self.cfg, self.urdf_text))

    # ------------------------------------------------------------------ model read-back
    def _read_model(self, where: str) -> None:
        model = self.model
        ids = []
        for name in JOINT_NAMES:
            if not model.existJointName(name):
                raise ValueError(f"{where}: joint {name!r} not found (need {', '.join(JOINT_NAMES)})")
            ids.append(model.getJointId(name))
        for k, (name, jid) in enumerate(zip(JOINT_NAMES, ids)):
            if model.parents[jid] != (ids[k - 1] if k else 0):
                raise ValueError(f"{where}: joint {name!r} must be a child of "
                                 f"{JOINT_NAMES[k - 1] if k else 'the fixed base'} (serial chain)")
            self._check_planar_joint(where, name, jid)
        self.joint_ids = tuple(ids)
        q_index = [model.joints[j].idx_q for j in ids]
        if model.nq != 3:
            raise ValueError(f"{where}: the model must have exactly the 3 arm joints, it has nq = {model.nq}")

        placements = [model.jointPlacements[j].translation for j in ids]
        self.boom_foot = _frozen(placements[0][[0, 2]])
        for name, p in zip(JOINT_NAMES[1:], placements[1:]):
            if abs(p[1]) > PLANAR_TOLERANCE or abs(p[2]) > PLANAR_TOLERANCE:
                raise ValueError(f"{where}: joint {name!r} origin {p.tolist()} must lie on the parent's x-axis")
        if abs(placements[0][1]) > PLANAR_TOLERANCE:
            raise ValueError(f"{where}: joint 'boom_joint' origin {placements[0].tolist()} must have y = 0")

        if not model.existFrame(TIP_LINK):
            raise ValueError(f"{where}: frame {TIP_LINK!r} (the bucket cutting edge) not found")
        self.tip_frame_id = model.getFrameId(TIP_LINK)
        tip = model.frames[self.tip_frame_id]
        if tip.parentJoint != ids[2]:
            raise ValueError(f"{where}: frame {TIP_LINK!r} must be attached to the bucket")
        tip_xyz = tip.placement.translation
        if abs(tip_xyz[1]) > PLANAR_TOLERANCE or abs(tip_xyz[2]) > PLANAR_TOLERANCE:
            raise ValueError(f"{where}: frame {TIP_LINK!r} at {tip_xyz.tolist()} must lie on the bucket x-axis")
        self.lengths = _frozen([placements[1][0], placements[2][0], tip_xyz[0]])
        if np.any(self.lengths <= 0):
            raise ValueError(f"{where}: link lengths {self.lengths.tolist()} must be > 0 (along +x)")

        self.link_frame_ids = tuple(model.getFrameId(n) if model.existFrame(n) else -1 for n in LINK_NAMES)
        inertias = [model.inertias[j] for j in ids]
        self.masses = _frozen([i.mass for i in inertias])
        self.coms = _frozen([i.lever[[0, 2]] for i in inertias])
        self.inertias_yy = _frozen([i.inertia[1, 1] for i in inertias])
        self.joint_lower = _frozen(model.lowerPositionLimit[q_index])
        self.joint_upper = _frozen(model.upperPositionLimit[q_index])

    def _check_planar_joint(self, where: str, name: str, jid: int) -> None:
        joint = self.model.joints[jid]
        shortname = joint.shortname()
        placement = self.model.jointPlacements[jid]
        if not np.allclose(placement.rotation, np.eye(3), atol=PLANAR_TOLERANCE, rtol=0.0):
            raise ValueError(f"{where}: joint {name!r} origin must not rotate (rpy = 0 0 0)")
        if shortname == "JointModelRevoluteUnaligned":
            axis = np.asarray(joint.extract().axis).ravel()
            if np.allclose(axis, [0.0, -1.0, 0.0], atol=PLANAR_TOLERANCE, rtol=0.0):
                return
        raise ValueError(f"{where}: joint {name!r} must be revolute about (0, -1, 0) (planar arm), "
                         f"got {shortname}")

    def __repr__(self) -> str:
        l1, l2, l3 = self.lengths.tolist()
        return f"Arm(l1={l1!r}, l2={l2!r}, l3={l3!r}, A={self.boom_foot.tolist()}, source={self.cfg.source!r})"
