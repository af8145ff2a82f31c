<?xml version="1.0" encoding="UTF-8" ?>
<!-- The participant of a listener process (recorder, live view) where the others discover
     LOCALHOST only (ros_env.listen_over_udp). A writer to a shared-memory reader locks the
     reader's port, and a reader frozen while it holds that lock (SIGSTOP, Ctrl-Z, a
     debugger) blocks the writer: the NS's and the PS's loops (docs/reliability.md). So this
     is what rmw_fastrtps sets up for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (no multicast,
     one unicast discovery locator, 127.0.0.1 as initial peer, ports for 32 participants)
     without its shared-memory transport, and with a 4 MiB receive buffer (the kernel caps it
     at net.core.rmem_max): at the OS default of 208 KiB a lock-step burst overflowed the
     recorder's socket, and a depth-1 writer (a standard actuator node) cannot repair what
     was dropped. Lease and writer settings as in fastdds_profile.xml (a test keeps the two
     in step). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_localhost</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="sstp_listener_participant" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>udp_localhost</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec></leaseDuration>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList><locator><udpv4/></locator></metatrafficUnicastLocatorList>
        <initialPeersList><locator><udpv4><address>127.0.0.1</address></udpv4></locator></initialPeersList>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="sstp_writer" is_default_profile="true">
    <qos>
      <reliability><max_blocking_time><sec>3</sec></max_blocking_time></reliability>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
