# ROS parameters of the excavator_ros nodes: the one place their defaults live.
#
# The nodes read their defaults from this file (excavator_ros.nodes.common.node_defaults), and it loads as
# a ROS parameters file too:  ros2 run excavator_ros simulator --ros-args --params-file config/nodes.yaml
# Keys "/**/<node>" match the node in any namespace (-r __ns:=/ex1). SI units. Every float is written as a
# float (ROS parameters are typed: 100 would declare an integer).
#
# Numbers of the machine or of the dig (sample rate of the path, standard duration and profile) are NOT
# here: they live in config/excavator.yaml; an empty string / 0.0 below means "take it from there".

/**/simulator:
  ros__parameters:
    config_file: ""              # excavator.yaml to use; "": the installed one
    urdf_file: ""                # URDF file of the rigid bodies; "": generated from the config
    robot_description: ""        # URDF text instead of urdf_file (as robot_state_publisher takes it)
    condition: "mixed"           # mixed: follow cylinder_trajectory; force: integrate force_command
    state_rate_hz: 100.0         # rate of the state topics (sim time), >= 1000 supported
    clock_rate_hz: 100.0         # /clock rate in sim time (first sample of each period + last of a run); 0.0: every sample
    physics_rate_hz: 1000.0      # largest internal RK4 step is 1/physics_rate_hz (force condition)
    real_time_factor: 1.0        # 1.0: paced by the wall clock; 0.0: as fast as the subscribers take it
    spin_wait_s: 0.0003          # pacing: sleep until this long before each sample's deadline, busy-wait the rest
    wait_for_subscribers: 0      # stream a run only when every state topic has this many reliable subscribers, all matched
    subscriber_timeout_s: 30.0   # give up (run_status error) when they have not matched by then
    inflight_window: 0           # >0: every N samples wait for all acknowledgements (slow: Fast DDS acks on its heartbeat)
    ack_timeout_s: 10.0          # longest wait for acknowledgements before a warning

/**/trajectory_generator:
  ros__parameters:
    config_file: ""              # excavator.yaml to use; "": the installed one
    profile: ""                  # deep | medium | shallow; "": digging.standard_profile of the config
    duration: 0.0                # digging time (s); 0.0: digging.standard_duration_s (or the file's own)
    path_file: ""                # CSV (t,x,z,pitch) or YAML tip path instead of a paper profile
    sample_rate_hz: 0.0          # path samples per second; 0.0: digging.sample_rate_hz (file: its own samples)

/**/ik_solver:
  ros__parameters:
    config_file: ""              # excavator.yaml to use; "": the installed one
    urdf_file: ""                # URDF file of the rigid bodies; "": generated from the config

/**/bag_recorder:
  ros__parameters:
    bag_path: ""                 # bag folder to create (never overwritten); "": rosbag2_<date>-<time>
    storage: "mcap"              # mcap | sqlite3
    flush_period_s: 0.5          # open chunk written to disk at least this often: the most a SIGKILL loses
    status_period_s: 0.2         # recorder_status updates / polling for topics of unknown type
    stamp_clock: "node"          # bag time of unstamped messages: node (its clock) | recorded_clock (latest /clock recorded)
    metadata_json: ""            # JSON object stored in the bag's custom_data (profile, duration, condition)
