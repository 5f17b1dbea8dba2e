"""Demonstrations on the real xArm: the arm and camera with the VIVE teleoperation and recorder.

    ros2 launch gnfactor_bringup collect_robot.launch.py robot_ip:=192.168.1.xxx
        [vr_calibration_file:=...] [output_dir:=~/gnfactor_episodes]

The same arm and camera as robot.launch.py, with vive (the VIVE controller through SteamVR),
teleop, servo and record (gnfactor_bringup.graph, 'collect_robot'). docs/robot.md, "Collecting
demonstrations".
"""

from gnfactor_bringup.launch_adapter import generate


def generate_launch_description():
    return generate('collect_robot')
