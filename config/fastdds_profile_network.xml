<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of valvetrain_twin for a bench network: as config/fastdds_profile.xml
  (the default, loopback only) without the interface allowlist, so that UDPv4 uses every interface
  and other hosts on the ROS_DOMAIN_ID reach the nodes (and may set their parameters). Choose it with
      export FASTDDS_DEFAULT_PROFILES_FILE=<share>/valvetrain_twin/config/fastdds_profile_network.xml
  and, on a network you do not own, ROS 2 security (README, "Middleware").

  The one change from Fast DDS's built-in transports (shared memory + UDPv4) is the shared-memory
  segment: 8 MiB instead of 512 KiB. A sample block of 3214 samples x 14 channels is 360 kB, so the
  default segment holds one block: at 1 kHz with two readers (monitor and recorder) delivery then
  stalls (measured with bare rclpy, 1 kHz, two subscribers: p99 16 ms at 360 kB, 200 ms and losses
  at 720 kB; with 8 MiB: p99 0.85 ms and 0.93 ms).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>valvetrain_twin_net_shm</transport_id>
        <type>SHM</type>
        <segment_size>8388608</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>valvetrain_twin_net_udp4</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="valvetrain_twin_network" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>valvetrain_twin_net_shm</transport_id>
          <transport_id>valvetrain_twin_net_udp4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- Endpoint defaults, read because use_twin_dds_profile also sets RMW_FASTRTPS_USE_QOS_FROM_XML=1:
         rmw_fastrtps's own defaults (synchronous publication, no data sharing) except the history
         memory: a sample's payload is allocated when it is written / arrives and freed when it
         leaves the history (DYNAMIC), where rmw's PREALLOCATED_WITH_REALLOC pool keeps every buffer
         at the largest size it ever held. Readers: monitor_node fed 20 blocks of 112 MB kept 2.2 GB
         after refusing them all; with DYNAMIC it is back at its start RSS (+1 MB). Writers: a
         publisher of 100 kB blocks whose reader was stopped for 4 s kept +30-56 MB after the
         backlog was sent; with DYNAMIC (and the nodes' periodic malloc_trim) it is back at its start
         (test/test_message_memory.py, benchmarks/bench_backlog_memory.py). The ROS QoS of each
         topic (depth, reliability, durability) is still the node's. -->
    <data_writer profile_name="valvetrain_twin_writer" is_default_profile="true">
      <qos>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="valvetrain_twin_reader" is_default_profile="true">
      <qos>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_reader>
  </profiles>
</dds>
