<?xml version="1.0" encoding="UTF-8" ?>
<!-- The tests' Fast DDS participants: UDPv4 only (a SIGKILLed process leaves no shared-memory segment) with 4 MiB socket buffers.
     The system's default socket buffer (net.core.rmem_default, 208 KiB) seems too small for a
     process with two rigs receiving eight topics a step from each under CPU load: 2 of 16 such
     runs stalled with it, 0 of 46 with 4 MiB (docs/reliability.md; a correlation). Linux caps the size at
     net.core.rmem_max / wmem_max (4 MiB on the machine measured; 208 KiB on a stock kernel). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sma_nodes_tests" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <!-- the discovery of the package's own profile (src/sma_nodes/sma_nodes/nodes/fastdds.xml) -->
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
</dds>
