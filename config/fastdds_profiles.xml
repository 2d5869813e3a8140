<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the excavator_ros node graph (set as FASTDDS_DEFAULT_PROFILES_FILE by
  excavator_ros.cli.graph.ProcessGraph for every node it starts).

  Reliable writers announce what they hold with a periodic heartbeat; readers acknowledge only in reply
  to one. The Fast DDS default period is 3 s, so a keep_all writer's history (and any
  wait_for_all_acked, the simulator's optional inflight_window) waits up to 3 s for acknowledgements.
  A 10 ms period bounds that wait to about 10 ms. Only this timing is set here: every QoS policy
  (reliability, durability, history) still comes from the nodes (rmw_fastrtps ignores XML QoS unless
  RMW_FASTRTPS_USE_QOS_FROM_XML=1).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="excavator_ros_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
