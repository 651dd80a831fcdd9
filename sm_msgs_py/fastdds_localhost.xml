<?xml version="1.0" encoding="UTF-8" ?>
<!-- Keeps every DDS socket of a participant on the loopback interface (plus shared memory).
     Applied by sm_msgs_py.ros_env while discovery is LOCALHOST; not applied once a user opens
     discovery up (SM_DISCOVERY=SUBNET), so that multi-machine runs use the default transports. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>sm_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>sm_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="sm_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>sm_udp_loopback</transport_id>
        <transport_id>sm_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <!-- A reliable writer learns that its readers have a sample from their ACKNACKs, which answer
       its heartbeats: every 3 s by default. A node's final counters waited that long for their
       acknowledgement at every stop (3.5 s of a small launcher run's 18 s); 200 ms costs a few
       small loopback packets per writer and second. -->
  <data_writer profile_name="sm_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>200000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
