# `ros2 run gnfactor_episodes record --ros-args --params-file config/record.yaml`
/**:
  ros__parameters:
    output_dir: ~/gnfactor_episodes
    topics:
      - /camera/camera/color/image_raw
      - /camera/camera/aligned_depth_to_color/image_raw
      - /camera/camera/color/camera_info
      - /joint_states
      - /gnfactor/keyframe/pose
      - /gnfactor/keyframe/gripper
      - /gnfactor/keyframe/status
      - /gnfactor/instruction
      - /gnfactor/episode/event
    extra_topics: ['']            # more topics; types discovered from the graph if not below
    topic_types:
      - /camera/camera/color/image_raw=sensor_msgs/msg/Image
      - /camera/camera/aligned_depth_to_color/image_raw=sensor_msgs/msg/Image
      - /camera/camera/color/camera_info=sensor_msgs/msg/CameraInfo
      - /joint_states=sensor_msgs/msg/JointState
      - /gnfactor/keyframe/pose=geometry_msgs/msg/PoseStamped
      - /gnfactor/keyframe/gripper=sensor_msgs/msg/JointState
      - /gnfactor/keyframe/status=action_msgs/msg/GoalStatus
      - /gnfactor/instruction=std_msgs/msg/String
      - /gnfactor/episode/event=std_msgs/msg/String
    transient_local_topics: [/gnfactor/instruction]
    best_effort_topics: ['']
    queue_depth: 100
    compression: none             # or zstd (MCAP chunk compression)
    chunk_period: 1.0             # s; a SIGKILL loses at most this much
    min_free_bytes: 536870912     # 512 MiB: below this the episode stops, marked incomplete
    max_queue_bytes: 1073741824   # 1 GiB of received-but-unwritten data before drops
    robot_model: xarm6
    camera_calibration_file: ''   # extrinsics YAML (docs/interfaces.md) for the metadata
    recover_on_start: true
    discovery_period: 1.0
