<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Loaded by every etoc process (etoc_agent/ros/qos.py: use_dds_profile), unless
  FASTRTPS_DEFAULT_PROFILES_FILE names another file. It bounds every reader: an etoc
  reader keeps ALL (qos.py: READER_QOS), so without a bound a flood of forged samples
  would grow it without end. At 256 samples a full reader refuses new ones, and a
  refused genuine sample waits in its writer's history (500 deep for state, control and
  acks) to be resent. The cost of a flood is docs/security.md#what-a-flood-costs.
  max_samples_per_instance must be at least every reader's KEEP_LAST depth (100 at most).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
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
  </profiles>
</dds>
