"""Sim + state_publisher + trajectory, for RViz.

    ros2 launch gnfactor_bringup sim_motion.launch.py

Arguments (camera_profile:=640x480|128x128, realtime:=true|false, calibration_file:=...) and
nodes come from gnfactor_bringup.graph ('sim_motion'), as for
`ros2 run gnfactor_bringup graph sim_motion`. View: `rviz2 -d <share>/config/gnfactor.rviz`.
"""

from gnfactor_bringup.launch_adapter import generate


def generate_launch_description():
    return generate('sim_motion')
