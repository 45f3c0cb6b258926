rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 8000000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 22005
  topics_with_message_count:
  - topic_metadata:
      name: /sma_rig_7128_0/clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: ''
    message_count: 4401
  - topic_metadata:
      name: /sma_rig_7128_0/reference
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: ''
    message_count: 4401
  - topic_metadata:
      name: /sma_rig_7128_0/current
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: ''
    message_count: 4401
  - topic_metadata:
      name: /sma_rig_7128_0/contraction
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: ''
    message_count: 4401
  - topic_metadata:
      name: /sma_rig_7128_0/temperature
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: ''
    message_count: 4401
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - sample_run_0.mcap
  files:
  - path: sample_run_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
    duration:
      nanoseconds: 8000000000
    message_count: 22005
  custom_data: null
  ros_distro: jazzy
