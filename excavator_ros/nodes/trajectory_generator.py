"""trajectory_generator: publishes the commanded bucket-tip path once, latched, as ``bucket_tip_path``.

The path is a paper path of section 3.1 (``profile`` deep | medium | shallow, ``duration``, sampled at
``sample_rate_hz``: :func:`excavator_ros.model.trajectories.paper_path`) or a user file (``path_file``, CSV
``t,x,z,pitch`` or YAML: :func:`~excavator_ros.model.trajectories.load_path_file`), both through
:func:`excavator_ros.model.pipeline.dig_path` -- the same path ``excavator dig`` checks offline.

Message: nav_msgs/Path in ``base_link``, one PoseStamped per sample; pose stamp = time from the start of
the path (s), position ``(x, 0, z)`` (m), orientation = the bucket angle phi as a rotation about
(0, -1, 0) (docs/architecture.md). QoS reliable + transient_local, depth 1: late joiners get it.
``header.stamp`` = the node's clock when it publishes (sim time with ``use_sim_time``). That one reading
is all the node needs a clock for, so right after it the node sets its own ``use_sim_time`` to false:
rclpy then drops the /clock subscription, which would cost a callback per sim clock tick while the node
only serves its latched path.
Unset parameters (``""`` / ``0.0``) take the config's digging.standard_profile, standard_duration_s and
sample_rate_hz. A duration longer than the config's digging.max_duration_s (or more samples than
digging.max_samples) is refused by the model (trajectories), a bad parameter or path file likewise: one
logged error line and exit code 1.
"""
from __future__ import annotations

import math

from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.parameter import Parameter

from excavator_ros.model import pipeline
from excavator_ros.model.trajectories import PROFILES
from excavator_ros.nodes.common import (
    TOPICS,
    Param,
    SetupError,
    declare,
    load_cfg,
    model_params,
    node_defaults,
    node_main,
    path_message,
)

NODE_NAME = "trajectory_generator"
DEFAULTS = node_defaults(NODE_NAME)
PARAMS = (
    *model_params(DEFAULTS, urdf_file=False),
    Param("profile", DEFAULTS["profile"], "Paper path; empty: digging.standard_profile of the config.",
          choices=("", *PROFILES)),
    Param("duration", DEFAULTS["duration"], "Digging time (s), at most digging.max_duration_s of the config; "
          "0.0: digging.standard_duration_s (with path_file: must match the file or be 0.0).",
          range=(0.0, math.inf)),
    Param("path_file", DEFAULTS["path_file"], "CSV (t,x,z,pitch) or YAML tip path file instead of a profile."),
    Param("sample_rate_hz", DEFAULTS["sample_rate_hz"], "Path samples per second; 0.0: digging.sample_rate_hz "
          "(path_file: its own samples).", range=(0.0, 1.0e5)),
)


class TrajectoryGenerator(Node):
    """Publishes ``bucket_tip_path`` once (latched)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare(self, PARAMS)
        cfg = load_cfg(p["config_file"])
        try:
            tip_path = pipeline.dig_path(cfg, p["profile"] or cfg.digging.standard_profile, p["duration"] or None,
                                         p["path_file"] or None, p["sample_rate_hz"] or None)
        except (ValueError, OSError) as exc:
            name = "path_file" if p["path_file"] else "profile/duration/sample_rate_hz"
            raise SetupError(f"parameter {name}: {' '.join(str(exc).split())}") from None
        self._publisher = self.create_publisher(Path, "bucket_tip_path", TOPICS["bucket_tip_path"].qos)
        self._publisher.publish(path_message(tip_path, self.get_clock().now().to_msg()))
        if self.get_parameter("use_sim_time").value:
            # The one clock reading this node needs is done: stop following /clock (rclpy's TimeSource
            # would run a callback per sim clock tick for nothing while the latched path is served).
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.get_logger().info(f"published {tip_path.name} path: {tip_path.t.size} poses over "
                               f"{tip_path.duration:.3f} s on {self._publisher.topic_name}")


main = node_main(NODE_NAME, __doc__, PARAMS, TrajectoryGenerator)


if __name__ == "__main__":
    raise SystemExit(main())
