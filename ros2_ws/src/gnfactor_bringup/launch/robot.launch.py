"""The real xArm and RealSense with the policy.

    ros2 launch gnfactor_bringup robot.launch.py robot_ip:=192.168.1.xxx checkpoint:=DIR
        [instruction:='push the lime button'] [dof:=6]
        [calibration_file:=~/.gnfactor/camera_calibration.yaml] [dry_run:=true] [confirm:=true]

Includes xarm_ros2's ros2_control bringup (xarm_controller/_robot_ros2_control.launch.py, with
the gripper) and realsense2_camera (rs_launch.py, 640x480 at 30 Hz, depth aligned), spawns the
arm's JointTrajectoryController, and starts state_publisher (the calibrated camera on
/tf_static), voxelizer, trajectory (config/robot.yaml: speed_scale 0.25, confirm) and act.
Everything comes from gnfactor_bringup.graph ('robot'). Read docs/robot.md before the first run.
"""

from gnfactor_bringup.launch_adapter import generate


def generate_launch_description():
    return generate('robot')
