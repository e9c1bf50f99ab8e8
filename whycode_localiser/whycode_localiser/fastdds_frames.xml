<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS 2.x profile for processes that publish or read 1080p camera frames on one machine
  (see whycode_localiser/frame_transport.py). Select it with
    FASTRTPS_DEFAULT_PROFILES_FILE=<this file> ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
  (rmw_fastrtps replaces the XML transports with its own under LOCALHOST, and Fast DDS 2.x does
  not read FASTDDS_DEFAULT_PROFILES_FILE).
  - Shared memory with a 16 MB segment: the default 512 kB segment of the *writer* holds a
    quarter of a 2 MB frame, and best-effort frames that do not fit are lost whole.
  - Localhost only: every UDP socket binds 127.0.0.1, discovery goes to 127.0.0.1 peers (up to
    32 participants), and nodes left on the default LOCALHOST settings still discover these.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_frames</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_localhost</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="fl_swarm_localhost_frames" is_default_profile="true">
    <rtps>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <userTransports>
        <transport_id>shm_frames</transport_id>
        <transport_id>udp_localhost</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
