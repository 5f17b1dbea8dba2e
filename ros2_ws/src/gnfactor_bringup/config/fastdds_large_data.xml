<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for the recording graph (camera, sim, recorder, probes): a 64 MiB shared
     memory segment so 640x480 images travel whole over shared memory. With the default 512 KiB
     segment they go over loopback UDP in fragments, and under CPU load the fragments overflow
     the socket buffer: reliable KEEP_LAST publishers then lose messages.
     Use: export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix gnfactor_bringup)/share/gnfactor_bringup/config/fastdds_large_data.xml
     (scripts/env.sh does this for every process it starts) -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_big</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
      <maxMessageSize>4194304</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="default_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_big</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
