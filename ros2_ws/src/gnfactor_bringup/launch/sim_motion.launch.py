"""Sim + motion graph for apt-installed ROS 2 Jazzy (`ros2 launch gnfactor_bringup sim_motion.launch.py`).

With state_publisher for RViz: `rviz2 -d <gnfactor_bringup share>/config/gnfactor.rviz`.

Uses the same parameter files as the pip-only start-up (gnfactor_bringup.process_graph).
Arguments: camera_profile:=640x480|128x128, realtime:=true|false.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    sim_cfg = os.path.join(get_package_share_directory('xarm_sim_bridge'), 'config')
    motion_cfg = os.path.join(get_package_share_directory('xarm_motion'), 'config',
                              'trajectory.yaml')
    sim_params = [os.path.join(sim_cfg, 'sim.yaml')]
    if LaunchConfiguration('camera_profile').perform(context) == '128x128':
        sim_params.append(os.path.join(sim_cfg, 'sim_128x128.yaml'))
    realtime = LaunchConfiguration('realtime').perform(context) == 'true'
    return [
        Node(package='xarm_sim_bridge', executable='sim', output='screen',
             parameters=[*sim_params, {'realtime': realtime}]),
        # /tf, /tf_static (robot and camera from the sim's calibration file), /robot_description.
        Node(package='xarm_sim_bridge', executable='state_publisher', output='screen',
             parameters=[{'use_sim_time': not realtime}]),
        Node(package='xarm_motion', executable='trajectory', output='screen',
             parameters=[motion_cfg, {'use_sim_time': not realtime}]),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('camera_profile', default_value='640x480'),
        DeclareLaunchArgument('realtime', default_value='true'),
        OpaqueFunction(function=_nodes),
    ])
