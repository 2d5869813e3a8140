"""ros2 launch excavator_ros excavator.launch.py [profile:=deep] [duration:=5.0] [namespace:=ex1] [record:=true]

The excavator node graph for a real ROS 2 installation (the ``launch`` packages are not pip-installable
here; ``excavator dig`` and the tests start the same graph with excavator_ros.cli.graph instead).

Every node reads config/nodes.yaml (its parameter defaults) and runs in ``namespace``; all nodes but the
simulator, which publishes /clock, run on sim time (``use_sim_time``). ``bag_path`` (with ``record:=true``)
is the bag folder bag_recorder creates; it must not exist.
"""
from __future__ import annotations

import os

try:
    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
except ImportError as exc:  # launch / launch_ros come with a ROS installation, not with the pip install
    raise ImportError(f"excavator.launch.py needs a ROS 2 installation with launch_ros ({exc})") from None

PACKAGE = "excavator_ros"
ARGUMENTS = {
    "namespace": ("", "namespace of the whole graph (e.g. ex1)"),
    "profile": ("", "deep | medium | shallow; empty: the config's standard profile"),
    "duration": ("0.0", "digging time in s; 0.0: the config's standard duration"),
    "path_file": ("", "CSV/YAML tip path file instead of a profile"),
    "condition": ("mixed", "mixed | force"),
    "real_time_factor": ("1.0", "1.0: wall-clock paced; 0.0: as fast as the subscribers take it"),
    "record": ("false", "true: also start bag_recorder"),
    "bag_path": ("", "bag folder to create (record:=true)"),
}


def generate_launch_description() -> LaunchDescription:
    params_file = os.path.join(get_package_share_directory(PACKAGE), "config", "nodes.yaml")
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}

    def node(executable: str, sim_time: bool, **params) -> Node:
        return Node(package=PACKAGE, executable=executable, name=executable, namespace=arg["namespace"],
                    output="screen", parameters=[params_file, {"use_sim_time": sim_time, **params}],
                    condition=IfCondition(arg["record"]) if executable == "bag_recorder" else None)

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        node("bag_recorder", True, bag_path=arg["bag_path"]),
        node("simulator", False, condition=arg["condition"], real_time_factor=arg["real_time_factor"]),
        node("ik_solver", True),
        node("trajectory_generator", True, profile=arg["profile"], duration=arg["duration"],
             path_file=arg["path_file"]),
    ])
