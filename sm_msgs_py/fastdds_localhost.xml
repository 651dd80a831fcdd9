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
</profiles>
