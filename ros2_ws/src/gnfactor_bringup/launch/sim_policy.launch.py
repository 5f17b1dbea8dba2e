"""The simulated policy graph for apt-installed ROS 2 Jazzy: sim + voxelizer + trajectory + act.

`ros2 launch gnfactor_bringup sim_policy.launch.py [checkpoint:=DIR] [task:=open_drawer]`
Same parameter files as `ros2 run gnfactor_bringup demo` (config/sim_policy.yaml over each
package's defaults). Publish an instruction on /gnfactor/instruction to start an episode.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, TimerAction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _share(package, *parts):
    return os.path.join(get_package_share_directory(package), *parts)


def _nodes(context):
    graph = _share('gnfactor_bringup', 'config', 'sim_policy.yaml')
    checkpoint = LaunchConfiguration('checkpoint').perform(context) or \
        _share('gnfactor_policy', 'checkpoints', 'sim50_open_drawer')
    episode = {'task': LaunchConfiguration('task').perform(context), 'variation': 0, 'seed': 7}
    return [
        Node(package='xarm_sim_bridge', executable='sim', name='sim', output='screen',
             parameters=[_share('xarm_sim_bridge', 'config', 'sim.yaml'), graph, episode]),
        # The voxelizer reads the calibration file the sim writes at start-up: start it after.
        TimerAction(period=5.0, actions=[Node(
            package='gnfactor_perception', executable='voxelizer', name='voxelizer',
            output='screen',
            parameters=[_share('gnfactor_perception', 'config', 'voxelizer.yaml'), graph])]),
        Node(package='xarm_motion', executable='trajectory', name='trajectory', output='screen',
             parameters=[_share('xarm_motion', 'config', 'trajectory.yaml')]),
        Node(package='gnfactor_policy', executable='act', name='act', output='screen',
             parameters=[_share('gnfactor_policy', 'config', 'act.yaml'), graph,
                         {'checkpoint': checkpoint}]),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('checkpoint', default_value=''),
        DeclareLaunchArgument('task', default_value='open_drawer'),
        OpaqueFunction(function=_nodes),
    ])
