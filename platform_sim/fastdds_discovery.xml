<?xml version="1.0" encoding="UTF-8"?>
<!-- The Fast DDS participant profile of the graph's processes (platform_sim/dds.py says when
     it applies). Fast DDS announces a participant 5 times in its first 0.5 s, then every 3 s;
     a participant created later hears of an earlier one only at that one's next announcement
     (measured here: 0 or 1.2-3 s, in two groups). So: every 50 ms in the first second, then
     every 250 ms. Each announcement is one small datagram per peer on the loopback. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="servo_emulator_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
            <initialAnnouncements>
              <count>20</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
