<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS defaults for sstp_ros processes (FASTRTPS_DEFAULT_PROFILES_FILE).
     Participant: a killed node stays in the ROS graph until its participant lease expires:
     20 s by default, long enough for a restarted PS to see a dead NS's /hs/command publisher
     as a second commander. A 3 s lease, announced every second, clears it within 3 s.
     Writers: a reliable reader that misses one sample accepts only the next ~255 while it
     waits for the repair, and the repair waits for the writer's next heartbeat: every 3 s by
     default. A recorder that fell behind for 0.3 s in a 1 kHz test therefore stopped
     receiving 255 samples later, for up to 3 s, and a PS killed meanwhile took ~345
     measurements with it (docs/reliability.md). A heartbeat every 0.1 s repairs such a gap
     before the window fills; in 1 kHz tests it cost no measurable latency
     (docs/reliability.md). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="sstp_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec></leaseDuration>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="sstp_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
