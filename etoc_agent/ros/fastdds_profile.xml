<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Loaded by every etoc process (etoc_agent/ros/qos.py: use_dds_profile), unless
  FASTRTPS_DEFAULT_PROFILES_FILE names another file. Three defaults:
  - participant: 30 initial discovery announcements 0.1 s apart (Fast DDS: 5). A process
    that starts while its peers are still starting was otherwise found only at the next
    periodic announcement (3 s): a lockstep launch of the paper example waited 2-2.5 s
    for one agent in each of 4 runs; with 30 it waited none (3.5-3.8 s in all, was 7.5 s).
  - data_writer: a heartbeat every 1 s while samples are unacknowledged (Fast DDS: 3 s).
    An agent leaving waits for its last messages to be acknowledged, and each waited out
    its whole 2 s (SETTLE_S) for the acknowledgement of its last ack; a refused or lost
    sample is also resent sooner. It was 0.1 s: at N = 128 (realtime, 16 per process,
    2026-12-25, two interleaved pairs) 1 s took the agents' DDS threads from 15.8-16.2 to
    12.1-12.8 us of CPU per agent-tick and the skew p99 from 755-903 to 316-470 ms; a
    5 s lockstep launch still ended in 4.2-4.4 s (4.1-6.3 at 0.1 s).
  - data_reader: an etoc reader keeps ALL (qos.py: READER_QOS), so without a bound a
    flood of forged samples would grow it without end. At 256 samples a full reader
    refuses new ones, and a refused genuine sample waits in its writer's history (500 deep
    for state, control and acks) to be resent. The cost of a flood is
    docs/security.md#what-a-flood-costs. max_samples_per_instance must be at least every
    reader's KEEP_LAST depth (100 at most).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="etoc_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_reader profile_name="etoc_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>256</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>256</max_samples_per_instance>
          <allocated_samples>16</allocated_samples>
        </resourceLimitsQos>
      </topic>
    </data_reader>
    <data_writer profile_name="etoc_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>1</sec>
          <nanosec>0</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
