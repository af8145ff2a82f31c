<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant defaults for sstp_ros processes (FASTRTPS_DEFAULT_PROFILES_FILE).
     A killed node stays in the ROS graph until its participant lease expires: 20 s by default,
     long enough for a restarted PS to see a dead NS's /hs/command publisher as a second
     commander. A 3 s lease, announced every second, clears it within 3 s. -->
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
</profiles>
