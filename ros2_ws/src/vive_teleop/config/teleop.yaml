# `teleop` and `vive` defaults. Set vr_calibration_file to the file `calibrate` wrote.
/**:
  ros__parameters:
    vr_calibration_file: ''
    scale: 1.0
    workspace_min: [0.05, -0.6, 0.0]
    workspace_max: [0.9, 0.6, 0.8]
    max_jump: 0.05
    urdf_path: ''             # robot URDF for the TCP anchor ('' = the xArm6); as trajectory's
    arm_joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    control_recorder: true
    device: openvr
    replay_file: ''
    loop: false
    replay_start_delay: 1.0   # replay: s after teleop subscribed before it starts
    rate: 90.0
    frame_id: vive_standing   # vive publishes its poses in it; teleop refuses poses in any other
    log_throttle: 1.0         # s between repeated log lines of one refused input
