# `sim` defaults: the 640x480 RealSense-like profile at real-time pacing.
/**:
  ros__parameters:
    control_period: 0.01
    physics_timestep: 0.0025
    realtime: true
    max_speed: 0.0           # realtime false: sim s per wall s at most (0 = no limit)
    controller_name: xarm6_traj_controller
    gripper_action_name: /xarm_gripper/gripper_action
    path_tolerance: 1.0
    goal_tolerance: 0.01
    goal_time: 0.5
    camera_namespace: /camera/camera
    camera_rate: 30.0
    image_width: 640
    image_height: 480
    focal_length: 615.0
    camera_position: [1.1, 0.0, 0.55]
    camera_target: [0.45, 0.0, 0.05]
    calibration_file: /tmp/gnfactor_sim/camera_calibration.yaml
    camera_frame_id: camera_color_optical_frame
    # Hand-eye calibration target: a ChArUco board held in the gripper (`calibrate`).
    calibration_board: false
    # Task suite: an episode built at start-up ('' = empty table); later ones via /sim/episode.
    task: ''
    variation: 0
    seed: 0
    task_state_rate: 5.0
    # Neural-field targets: N extra RGB-D views on a ring, rendered at each keyframe mark
    # (/gnfactor/episode/event) and on /sim/nerf_views/request; 0 = off.
    nerf_views: 0
    # ... and with every N-th camera frame of an episode, under its stamp (observation-time
    # field targets; collect --nerf-every); 0 = keyframes only.
    nerf_observation_every: 0
    nerf_image_size: [128, 128]
    nerf_focal_length: 110.0
    nerf_centre: [0.45, 0.0, 0.1]
    nerf_radius: 0.7
    nerf_height: 0.5
