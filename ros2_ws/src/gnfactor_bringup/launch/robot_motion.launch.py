"""The real xArm and RealSense with `trajectory` only.

    ros2 launch gnfactor_bringup robot_motion.launch.py robot_ip:=192.168.1.xxx [dof:=6]
        [speed_scale:=0.25] [confirm:=true]

For the hand-eye calibration (`ros2 run gnfactor_perception calibrate` in a second terminal:
it sends its poses as keyframes and needs no calibration file yet) and for moving the arm with
keyframes. The drivers, controller and motion node are those of robot.launch.py
(gnfactor_bringup.graph, 'robot_motion'). docs/robot.md, step 3.
"""

from gnfactor_bringup.launch_adapter import generate


def generate_launch_description():
    return generate('robot_motion')
