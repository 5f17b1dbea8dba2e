# Overlay for the real xArm (robot.launch.py, collect_robot.launch.py; gnfactor_bringup.graph):
# loaded after each package's own parameter file. Only what differs from the simulation and is
# not a launch argument is here: a node-specific section takes precedence over every /** value,
# the launch arguments included (rcl's rule), so a key here would silently beat its argument.
# speed_scale (0.25), confirm (true) and device (cuda) are the robot graphs' argument defaults.
# docs/robot.md explains each choice and the first-run checklist.
trajectory:
  ros__parameters:
    # The table plane the TCP never crosses along a planned motion, m in link_base. 0 = the
    # plane the arm's base stands on; raise it if the table is higher than the base.
    min_tcp_height: 0.0
    # The box every keyframe's TCP must lie in, m in link_base: measure your cell and shrink it.
    workspace_min: [0.15, -0.5, 0.0]
    workspace_max: [0.8, 0.5, 0.7]
    settle_timeout: 4.0      # the real controller settles slower than the sim at speed_scale 0.25
servo:
  ros__parameters:
    workspace_min: [0.15, -0.5, 0.0]
    workspace_max: [0.8, 0.5, 0.7]
teleop:
  ros__parameters:
    workspace_min: [0.15, -0.5, 0.0]
    workspace_max: [0.8, 0.5, 0.7]
act:
  ros__parameters:
    num_threads: 0           # torch's default on the robot PC (the sim graph uses 1)
    # On the robot an instruction the checkpoint was never trained on moves nothing: the policy
    # would press or grasp something anyway (docs/model.md, "Model cards").
    refuse_unknown_instructions: true
voxelizer:
  ros__parameters:
    # realsense2_camera publishes reliable (SYSTEM_DEFAULT) streams; best_effort takes them too
    # and never blocks the driver when the voxelizer falls behind.
    input_reliability: best_effort
state_publisher:
  ros__parameters:
    # The colour sensor in camera_link, from the driver's factory extrinsics: read yours with
    # `ros2 run tf2_ros tf2_echo camera_link camera_color_frame` (x, y, z m, qx, qy, qz, qw).
    # Only RViz uses it (the voxelizer reads the calibration file): a D435's nominal value.
    camera_link_to_color: [0.0, 0.015, 0.0, 0.0, 0.0, 0.0, 1.0]
