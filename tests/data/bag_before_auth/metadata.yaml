rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
  - bag_0.mcap
  duration:
    nanoseconds: 246369081
  starting_time:
    nanoseconds_since_epoch: 1797422615343899494
  message_count: 82
  topics_with_message_count:
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 8
  - topic_metadata:
      name: /etoc/tick
      type: etoc_msgs/msg/Tick
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1bae0baec1e5db9be51be9f45d9739a9091f0c000f5d25512a060f32588f17d5
    message_count: 4
  - topic_metadata:
      name: /etoc/status
      type: etoc_msgs/msg/RunStatus
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_ac53c4207978372246fc77e8d1d5e4e66e0d3932179f2c8bcc7181a693312632
    message_count: 3
  - topic_metadata:
      name: /etoc/plan
      type: etoc_msgs/msg/Plan
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_dc43bd8438e3322a9185ea4a308e554c032f6f74c496078a846025d6b6d11632
    message_count: 1
  - topic_metadata:
      name: /etoc/agent_1/state
      type: etoc_msgs/msg/StateBroadcast
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a1b835ebe33802167ae6181d07d6969ba273314061cd1b19b0ec10991d331eb7
    message_count: 3
  - topic_metadata:
      name: /etoc/agent_1/control
      type: etoc_msgs/msg/ControlUpdate
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_93bda72800908feb2d7f14eabaca618f525a8708d0ee70261053ee26ab7360ad
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_1/telemetry
      type: etoc_msgs/msg/Telemetry
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_0e68290815412ba80625188a7075d97eef8cb3f29e5c2ef3f607bced1aeb3e03
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_1/trajectory
      type: etoc_msgs/msg/Trajectory
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_03ac16e38c1de92d0f50933d6a1d2139093416dd60b658dbc64a22c989923f45
    message_count: 7
  - topic_metadata:
      name: /etoc/agent_2/state
      type: etoc_msgs/msg/StateBroadcast
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a1b835ebe33802167ae6181d07d6969ba273314061cd1b19b0ec10991d331eb7
    message_count: 4
  - topic_metadata:
      name: /etoc/agent_2/control
      type: etoc_msgs/msg/ControlUpdate
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_93bda72800908feb2d7f14eabaca618f525a8708d0ee70261053ee26ab7360ad
    message_count: 5
  - topic_metadata:
      name: /etoc/agent_2/telemetry
      type: etoc_msgs/msg/Telemetry
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_0e68290815412ba80625188a7075d97eef8cb3f29e5c2ef3f607bced1aeb3e03
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_2/trajectory
      type: etoc_msgs/msg/Trajectory
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_03ac16e38c1de92d0f50933d6a1d2139093416dd60b658dbc64a22c989923f45
    message_count: 7
  - topic_metadata:
      name: /etoc/agent_3/state
      type: etoc_msgs/msg/StateBroadcast
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a1b835ebe33802167ae6181d07d6969ba273314061cd1b19b0ec10991d331eb7
    message_count: 3
  - topic_metadata:
      name: /etoc/agent_3/control
      type: etoc_msgs/msg/ControlUpdate
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_93bda72800908feb2d7f14eabaca618f525a8708d0ee70261053ee26ab7360ad
    message_count: 9
  - topic_metadata:
      name: /etoc/agent_3/telemetry
      type: etoc_msgs/msg/Telemetry
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_0e68290815412ba80625188a7075d97eef8cb3f29e5c2ef3f607bced1aeb3e03
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_3/trajectory
      type: etoc_msgs/msg/Trajectory
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_03ac16e38c1de92d0f50933d6a1d2139093416dd60b658dbc64a22c989923f45
    message_count: 7
  - topic_metadata:
      name: /etoc/agent_4/state
      type: etoc_msgs/msg/StateBroadcast
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a1b835ebe33802167ae6181d07d6969ba273314061cd1b19b0ec10991d331eb7
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_4/control
      type: etoc_msgs/msg/ControlUpdate
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_93bda72800908feb2d7f14eabaca618f525a8708d0ee70261053ee26ab7360ad
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_4/telemetry
      type: etoc_msgs/msg/Telemetry
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_0e68290815412ba80625188a7075d97eef8cb3f29e5c2ef3f607bced1aeb3e03
    message_count: 2
  - topic_metadata:
      name: /etoc/agent_4/trajectory
      type: etoc_msgs/msg/Trajectory
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_03ac16e38c1de92d0f50933d6a1d2139093416dd60b658dbc64a22c989923f45
    message_count: 7
  compression_format: ''
  compression_mode: ''
  files:
  - path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797422615343899494
    duration:
      nanoseconds: 246369081
    message_count: 82
  custom_data:
    etoc.scenario: /work/wt-old/scenarios/paper_example.yaml
    etoc.clock_mode: lockstep
    etoc.ended: normal
  ros_distro: jazzy
