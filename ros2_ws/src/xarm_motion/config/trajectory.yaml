# `trajectory` defaults for the xArm6 with the UFACTORY gripper (the pybullet stand-in too).
# For an xArm7: urdf_path to its URDF, arm_joints joint1..joint7, controller_name xarm7_traj_controller.
# Every section is /** on purpose: a node-specific section (`trajectory:`) would take precedence
# over the per-run `-p` overrides (rcl applies /** values, -p included, before node-specific
# ones), so no graph or test could change these values.
/**:
  ros__parameters:
    # The robot (both motion nodes; ros_common.ROBOT_PARAMETERS): servo reads this file too.
    urdf_path: ''
    arm_joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    tcp_parent_link: xarm_gripper_base_link
    tcp_offset: [0.0, 0.0, 0.172]
    controller_name: xarm6_traj_controller
    gripper_action_name: /xarm_gripper/gripper_action   # xarm_api's GripperCommand action
    max_velocity: 2.14
    max_acceleration: 10.0
    max_jerk: 50.0
    plausible_velocity: 3.14   # /joint_states implying faster motion are refused
    workspace_min: [0.05, -0.6, -0.02]
    workspace_max: [0.9, 0.6, 0.8]
    gripper_timeout: 15.0
    speed_scale: 1.0            # 0.25 for first runs on a real arm
    # trajectory only (trajectory_node.TRAJECTORY_PARAMETERS); servo ignores these.
    approach_distance: 0.10
    approach_steps: 3
    pair_timeout: 0.5
    max_joint_state_age: 0.5
    state_wait: 1.0            # a keyframe waits for a fresh, consistent state (a sim reset)
    first_state_wait: 10.0     # ... and before the first sample ever came (start-up discovery)
    ik_position_tolerance: 0.001
    ik_rotation_tolerance: 0.01
    arrival_tolerance: 0.01
    settle_timeout: 2.0
    sample_period: 0.01
    min_tcp_height: -0.02       # table plane the TCP never crosses along a motion, m
    dry_run: false              # plan and show every keyframe, never move
    confirm: false              # each keyframe waits for ~/confirm or Enter
    confirm_timeout: 120.0
    debug_planning_delay: 0.0   # TEST ONLY: leave 0
