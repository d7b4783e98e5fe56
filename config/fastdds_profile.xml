<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of valvetrain_twin (loaded by every twin node through
  FASTDDS_DEFAULT_PROFILES_FILE unless that variable is already set; see
  valvetrain_twin.ros.common.use_twin_dds_profile and docs/interfaces.md).

  The one change from Fast DDS's built-in transports (shared memory + UDPv4) is the shared-memory
  segment: 8 MiB instead of 512 KiB. A sample block of 3214 samples x 14 channels is 360 kB, so the
  default segment holds one block: at 1 kHz with two readers (monitor and recorder) delivery then
  stalls (measured with bare rclpy, 1 kHz, two subscribers: p99 16 ms at 360 kB, 200 ms and losses
  at 720 kB; with 8 MiB: p99 0.85 ms and 0.93 ms).

  Reachable from this host only: UDPv4 (discovery, and data where shared memory is not used) is
  limited to the loopback interface. Without the allowlist the sockets bind to every interface: a
  participant on another interface (eth0, UDP only, unicast initial peer) discovered sim_node and
  crank_publisher and received 1,810 sample blocks in 12 s, whatever ROS_AUTOMATIC_DISCOVERY_RANGE
  said; with it, none (test/test_dds_profile.py repeats this). To open the twin to a bench network,
  use config/fastdds_profile_network.xml (README, "Middleware").
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>valvetrain_twin_shm</transport_id>
        <type>SHM</type>
        <segment_size>8388608</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>valvetrain_twin_udp4</transport_id>
        <type>UDPv4</type>
        <interfaces>
          <allowlist>
            <interface name="lo"/>
          </allowlist>
        </interfaces>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="valvetrain_twin" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>valvetrain_twin_shm</transport_id>
          <transport_id>valvetrain_twin_udp4</transport_id>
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
