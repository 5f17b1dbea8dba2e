"""The simulated policy graph for apt-installed ROS 2 Jazzy: sim + voxelizer + trajectory + act.

`ros2 launch gnfactor_bringup sim_policy.launch.py [task:=push_buttons] [variation:=1] [seed:=100000] [checkpoint:=DIR]`
(without checkpoint: the one gnfactor_policy ships for the task, as `demo` picks it).
Same parameter files as `ros2 run gnfactor_bringup demo` (config/sim_policy.yaml over each
package's defaults). Publish an instruction on /gnfactor/instruction to start an episode.
View it with `rviz2 -d <gnfactor_bringup share>/config/gnfactor.rviz` (state_publisher feeds it).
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
    task = LaunchConfiguration('task').perform(context)
    checkpoint = LaunchConfiguration('checkpoint').perform(context) or \
        _share('gnfactor_policy', 'checkpoints', f'sim50_{task}')
    episode = {'task': task, 'variation': int(LaunchConfiguration('variation').perform(context)),
               'seed': int(LaunchConfiguration('seed').perform(context))}
    return [
        Node(package='xarm_sim_bridge', executable='sim', name='sim', output='screen',
             parameters=[_share('xarm_sim_bridge', 'config', 'sim.yaml'), graph, episode]),
        # /tf, /tf_static (robot and camera from the sim's calibration file), /robot_description.
        Node(package='xarm_sim_bridge', executable='state_publisher', name='state_publisher',
             output='screen', parameters=[graph]),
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
        DeclareLaunchArgument('task', default_value='push_buttons'),
        DeclareLaunchArgument('variation', default_value='1'),
        DeclareLaunchArgument('seed', default_value='100000'),
        OpaqueFunction(function=_nodes),
    ])
