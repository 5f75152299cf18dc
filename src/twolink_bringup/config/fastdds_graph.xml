<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of every twolink process (nodes, runner, probe, player): each sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file before it starts ROS, unless you set your own.
  ROS QoS (reliability, history, depth, durability) still comes from the nodes; this file
  only sets what ROS QoS has no word for, and the transport.

  Transport, UDPv4 only (Fast DDS default: shared memory on one host as well). Fast DDS's
  shared-memory port is a queue behind a mutex in the shared segment; a process killed
  with kill -9 while it holds its own port's mutex (its receive thread pops under it)
  leaves it locked, and every process sending to that port then waits 1 s in each send
  (Boost's timed lock, Fast DDS's setting) with the writer's lock held, until the dead
  participant's lease runs out. Seen (stacks taken with gdb during the stall): the
  plant's publish() waiting on a writer whose heartbeat, on the participant's one event
  thread, was inside SharedMemManager::Port::try_push; a composed process stalled for
  3-4 s after the controller's kill -9 (1 kill in 63 over the fresh-clone suite runs,
  1 in 15 in a loop beside a busy core), and its participant announcements, queued
  behind those sends on the same thread, stopped for longer than its 3 s lease: the
  test probe dropped it and never saw its nodes again (Fast DDS does not re-send
  discovery data a peer acknowledged before it dropped the participant). UDP holds no
  lock across processes: 0 stalls in 60 kills in the same loop; the lockstep pace and
  start-up time of the default and isolated arrangements are as with shared memory, and
  a lockstep round trip between two processes on every step costs 7 % more (README). With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps
  would add its own shared-memory transport, so twolink confines discovery to loopback
  in a variant of this profile instead (twolink_ros/fastdds.py).

  Writers, a 50 ms heartbeat: a reliable writer repairs a lost sample only after the
  reader learns of it, from a heartbeat (Fast DDS default: every 3 s) or from a later
  sample. A lockstep graph sends nothing new while it waits for the lost sample, so after
  a drop (a network outage; on one host, a receiver starved of CPU long enough for its
  socket buffer to overflow) it would wait up to 3 s for the repair, longer than the
  lockstep timeout (2 s), and meanwhile a fast writer's history moves past the lost
  sample: gone for good. 50 ms repairs it while the writer still has it (the loop's
  writers keep 10000 samples, 4 s of a 2500 steps/s loop), for a few small messages per
  writer and reader per second.

  Participants, an announcement every 0.5 s (Fast DDS default: 3 s): a participant
  learns of one started before it only from that one's next periodic announcement, so a
  graph of several processes waited up to 3 s before every node saw every other
  (measured, the time from starting the processes to a matched graph with the recorder:
  realtime's three processes 3.7 s -> 1.7 s, six isolated ones 3.7 s -> 2.3 s; one
  process, 1.2 s either way), and a restarted node as long before it saw the others.
  The lease, 3 s (Fast DDS default: 20 s): a process killed with kill -9 stays a matched
  reliable reader of every writer for the lease, and each publish() to it costs more as
  its unacknowledged samples pile up (measured, an isolated realtime graph after kill -9
  of the controller: the bridge, at SCHED_FIFO, used 3.7-5.2 s of CPU in every 5 s until
  the lease ran out, a core taken from every other process; with 3 s, 1.1-1.5 s in
  every 5 s, as before the kill). Six
  announcements fit in a lease: a participant is declared gone only after 3 s without
  one (the longest outage and stall the tests make is 1 s).

  Readers, resource limits that let the history depth the node asked for hold: Fast DDS
  caps a reader at max_samples = 5000 whatever its depth (measured: a reader of depth
  100000 that took nothing kept 5000 of 20000 reliable samples; with these limits, all
  20000). The recorder's and the test probe's readers (depth 100000) need the room when
  they fall behind for a moment; a reader of depth 1 still keeps one sample.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>twolink_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="twolink_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>twolink_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseDuration>
            <sec>3</sec>
            <nanosec>0</nanosec>
          </leaseDuration>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="twolink_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
  <data_reader profile_name="twolink_reader" is_default_profile="true">
    <topic>
      <resourceLimitsQos>
        <max_samples>100000</max_samples>
        <max_instances>1</max_instances>
        <max_samples_per_instance>100000</max_samples_per_instance>
      </resourceLimitsQos>
    </topic>
  </data_reader>
</profiles>
