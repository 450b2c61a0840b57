<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the live chain (replay, primary, secondary) on a busy machine.

  A reliable reader gets a sample it missed (dropped from a full receive queue, or sent before the
  reader had matched the writer) only at the writer's next heartbeat: 3 s by default. At replay
  rate 4 that is 12 s of bag time, far beyond the secondary's imu_lag_s, so a GPS message repaired
  that late is applied late and the navigation differs from the offline run. With a 50 ms
  heartbeat the repair comes within about 50 ms of wall time.

  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE (FASTDDS_DEFAULT_PROFILES_FILE for Fast DDS 3),
  which importing limu_damping sets unless it is set already (docs/nodes.md, QoS). The QoS that
  ROS sets (reliability, history, depth) still comes from the nodes.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="limu_damping_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
