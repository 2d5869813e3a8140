"""File input/output of excavator_ros that needs no ROS installation (rosbag2 bags through ``rosbags``)."""
