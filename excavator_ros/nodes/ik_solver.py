"""ik_solver: bucket-tip path in, cylinder trajectory out (condition (b), displacement, of the paper).

Subscribes ``bucket_tip_path`` (nav_msgs/Path, transient_local: the trajectory_generator's or any other
publisher's) and publishes, latched, ``cylinder_trajectory``: trajectory_msgs/JointTrajectory over
``boom_cylinder, stick_cylinder, bucket_cylinder`` with positions = lengths c (m), velocities = rates
(m/s), accelerations (m/s^2) and time_from_start = pose stamp - first pose stamp (s). Its
``header.stamp`` is the path's (derived data keeps the stamp of what it was computed from), so the node
reads no clock and needs no ``use_sim_time``: it never subscribes ``/clock``, which costs every
use_sim_time node a callback per sim clock tick.

The conversion is :func:`excavator_ros.model.conditions.displacement` on the whole path at once: inverse
kinematics (eqs. 7-12, 16-17, with the one spline derivative rule of TipPath) and the cylinder maps
(eqs. 13-15). A malformed path (frame, NaN/inf, non-increasing stamps, non-planar pose) or a point out of
reach / outside a joint limit / outside a cylinder stroke (ReachError: index and reason) is logged as one
error line; nothing (not even part of it) is published, the last trajectory stays latched, and the node
keeps running.
"""
from __future__ import annotations

from nav_msgs.msg import Path
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from excavator_ros.model import conditions
from excavator_ros.model.kinematics import ReachError
from excavator_ros.nodes.common import (
    TOPICS,
    declare,
    joint_trajectory_message,
    load_arm,
    model_params,
    node_defaults,
    node_main,
    path_to_tip_path,
)

NODE_NAME = "ik_solver"
DEFAULTS = node_defaults(NODE_NAME)
PARAMS = model_params(DEFAULTS)


class IkSolver(Node):
    """bucket_tip_path -> cylinder_trajectory."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare(self, PARAMS)
        self.arm = load_arm(p["config_file"], p["urdf_file"])
        self.converted = 0
        self._publisher = self.create_publisher(JointTrajectory, "cylinder_trajectory",
                                                TOPICS["cylinder_trajectory"].qos)
        self.create_subscription(Path, "bucket_tip_path", self._on_path, TOPICS["bucket_tip_path"].qos)

    def _on_path(self, msg: Path) -> None:
        try:
            tip_path = path_to_tip_path("bucket_tip_path", msg)
            motion = conditions.displacement(self.arm, tip_path)
        except ReachError as exc:
            self.get_logger().error(f"bucket_tip_path rejected: point {exc.index}: {exc.reason}: {exc}")
            return
        except ValueError as exc:
            self.get_logger().error(f"bucket_tip_path rejected: {exc}")
            return
        out = joint_trajectory_message(self.arm.cylinder_names, motion.t - motion.t[0],
                                       msg.header.stamp, positions=motion.c, velocities=motion.cd,
                                       accelerations=motion.cdd)
        self._publisher.publish(out)
        self.converted += 1
        self.get_logger().info(f"published cylinder_trajectory #{self.converted}: {motion.t.size} points over "
                               f"{motion.t[-1] - motion.t[0]:.3f} s")


main = node_main(NODE_NAME, __doc__, PARAMS, IkSolver)


if __name__ == "__main__":
    raise SystemExit(main())
