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
     (docs/reliability.md). A service answers only once its response writer has matched the
     client's response reader, waiting at most the writer's max_blocking_time (rmw_fastrtps,
     rmw_send_response; 100 ms by default), else drops the answer ("client will not receive
     response") and the client waits for nothing: a resumed campaign's first /ps/get_state
     was lost so. 3 s, the participant lease, covers the late discoveries seen here. A
     KEEP_LAST writer (every HS stream) never blocks on a full history, so the loop is not
     affected. -->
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
    <qos>
      <reliability><max_blocking_time><sec>3</sec></max_blocking_time></reliability>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
