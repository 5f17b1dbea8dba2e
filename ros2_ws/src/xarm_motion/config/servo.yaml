# `servo` (teleoperation): follows /gnfactor/servo/target. Robot and limit parameters as in
# trajectory.yaml (same names); pass both files to keep them identical.
/**:
  ros__parameters:
    stale_timeout: 0.2
    max_joint_state_age: 0.5
    max_joint_jump: 0.5
