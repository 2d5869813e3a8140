<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the excavator_ros node graph (set as FASTDDS_DEFAULT_PROFILES_FILE by
  excavator_ros.cli.graph.ProcessGraph for every node it starts).

  Heartbeat: reliable writers announce what they hold with a periodic heartbeat; readers acknowledge only
  in reply to one. The Fast DDS default period is 3 s, so a keep_all writer's history (and any
  wait_for_all_acked, the simulator's optional inflight_window) waits up to 3 s for acknowledgements.
  A 10 ms period bounds that wait to about 10 ms.

  Writer history: a keep_all writer keeps every sample until each reliable reader has acknowledged it.
  With Fast DDS's default limit (5000 samples per writer) a simulator streaming faster than the bag
  recorder takes its messages filled each of its writers' histories up to that limit: tens of MB that
  showed as RSS growth while it streamed (docs/benchmarks.md, Memory). 512 samples per writer bound that
  at about 3 MB for all state topics; a writer whose history is full blocks in publish (max_blocking_time
  60 s, instead of failing after the default 100 ms) until the readers acknowledge: back-pressure, never a
  lost sample. The 512 are allocated when the writer is created (allocated_samples; default 32 and grown
  on demand), so the history's growth does not show as RSS growth while a run streams: about 4 MB more at
  start, then flat (docs/benchmarks.md, Memory). Readers keep the Fast DDS defaults: a reader limit makes
  a full reader reject samples, which the writer must then resend (slower, measured).

  Every ROS-mapped QoS policy (reliability kind, durability, history kind and depth) still comes from the
  nodes: rmw_fastrtps applies them over this default profile.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="excavator_ros_writer" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>512</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>512</max_samples_per_instance>
          <allocated_samples>512</allocated_samples>
        </resourceLimitsQos>
      </topic>
      <qos>
        <reliability>
          <max_blocking_time>
            <sec>60</sec>
            <nanosec>0</nanosec>
          </max_blocking_time>
        </reliability>
      </qos>
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
