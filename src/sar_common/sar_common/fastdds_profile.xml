<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the project's processes (sar_common.dds_profile): the mission harness
  gives it to every node and `replay` takes it, unless the user already set one
  (FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE).
  - 32 MB shared-memory segments instead of 0.5 MB: a participant that falls behind (the
    recorder, during a fast simulated mission) no longer has samples dropped in transport;
  - writer heartbeats every 0.1 s instead of 3 s: a sample that was dropped anyway is
    repaired within a tenth of a second, also on rare topics such as /search/status, so
    nothing published before the mission stops is missing from the recording, and a
    writer waiting for its readers' acknowledgements (replay - -wait-for-acks) waits a
    tenth of a second, not three;
  - a participant announcement every 0.5 s instead of 3 s: when the first exchange between a
    new participant and the others misses (here about one start in four), discovery waits
    for the next announcement, up to 3 s, and a mission's start waits for three discoveries in
    a row (recorder, simulator, harness). bench/bench_discovery.py, 15 starts of a late
    subscriber: its first latched sample after 0.13 s mean, 0.52 s at worst, against 0.61 s
    and 2.8 s with Fast DDS's defaults; an idle participant's CPU 2.7 against 1.5 ms a second.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sar_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>sar_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sar_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports>
          <transport_id>sar_shm</transport_id>
          <transport_id>sar_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="sar_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
