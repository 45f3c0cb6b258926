<?xml version="1.0" encoding="UTF-8" ?>
<!-- sma_nodes' Fast DDS participant profile (nodes.base.discovery_profile): every process of the
     rig loads it unless a profile of the user's is set (FASTRTPS_DEFAULT_PROFILES_FILE or
     FASTDDS_DEFAULT_PROFILES_FILE) or another RMW runs. Discovery only; transports,
     QoS and everything else stay Fast DDS's defaults.

     Measured (2 cores, one busy loop per core): with the defaults (5 initial announcements
     100 ms apart, then one every 3 s), 7 of 16 node starts were seen by a running process only
     ~3 s late, at the first periodic announcement; with 10 initial announcements and one a
     second after them, 0 of 32 (at most 0.85 s from the process start). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="sma_nodes" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
