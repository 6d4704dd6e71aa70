<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile the mission harness gives every node (FASTRTPS_DEFAULT_PROFILES_FILE),
  unless the user already set one.
  - 32 MB shared-memory segments instead of 0.5 MB: a participant that falls behind (the
    recorder, during a fast simulated mission) no longer has samples dropped in transport;
  - writer heartbeats every 0.1 s instead of 3 s: a sample that was dropped anyway is
    repaired within a tenth of a second, also on rare topics such as /search/status, so
    nothing published before the mission stops is missing from the recording.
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
