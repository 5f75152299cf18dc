<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for a graph split across hosts (twolink up --network sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless you set your own).

  Why: a reliable writer repairs a lost sample only after the reader learns of it, from a
  heartbeat (Fast DDS default: every 3 s) or from a later sample. A lockstep graph sends
  nothing new while it waits for the lost sample, so after a network drop it would wait up
  to 3 s for the next heartbeat, longer than the lockstep timeout (2 s): the run would
  change. A 50 ms heartbeat resumes it within ~50 ms of the link coming back, for a few
  small messages per writer and reader per second. ROS QoS (reliability, history, depth,
  durability) still comes from the nodes; this file only sets what ROS QoS has no word for.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="twolink_network_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
