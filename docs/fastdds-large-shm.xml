<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS: a 32 MB shared-memory segment (default 512 kB), so a 640x480 32FC1 depth Image (1.2 MB)
     between processes on one host goes through shared memory instead of UDP fragments; UDPv4 kept
     for other hosts. Use: FASTDDS_DEFAULT_PROFILES_FILE=docs/fastdds-large-shm.xml for every process
     of the graph (the camera driver, mua-nbv ros). Measured in docs/ros2.md. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_big</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="big_shm" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_big</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
