"""A `gnfactor_bringup.graph` description as a launch.LaunchDescription (apt-installed ROS 2).

The launch files are one line each (`generate('<graph>')`): every node, parameter file and
included upstream launch file comes from gnfactor_bringup.graph, which the pip-only starter
(`ros2 run gnfactor_bringup graph`) and evaluate use too. `launch` and `launch_ros` are
imported here only, so the rest of the package works where they are not installed.
"""

from __future__ import annotations

import os
import sys

from .graph import GRAPHS, Graph, GraphError, LaunchInclude, build
from .process_graph import AFTER_FILE_TIMEOUT, NodeProcess


def generate(name: str):
    """Return graph `name`'s LaunchDescription: its arguments, then the graph built from them."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    spec = GRAPHS[name]
    return LaunchDescription(
        [
            DeclareLaunchArgument(a.name, default_value=a.default, description=a.description)
            for a in spec.arguments
        ]
        + [OpaqueFunction(function=_expand, args=[name])]
    )


def _expand(context, name: str) -> list:
    from launch.substitutions import LaunchConfiguration

    values = {a.name: LaunchConfiguration(a.name).perform(context) for a in GRAPHS[name].arguments}
    try:
        graph: Graph = build(name, values)
    except GraphError as exc:
        # launch prints the exception and exits non-zero: say which graph and what was wrong.
        raise RuntimeError(f'{name}.launch.py: {exc}') from None
    return [include_action(i) for i in graph.includes] + [
        a for n in graph.nodes for a in node_actions(n)
    ]


def include_action(include: LaunchInclude):
    """IncludeLaunchDescription of share/<package>/launch/<file>, looked up by package name."""
    from ament_index_python.packages import get_package_share_directory
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    path = os.path.join(get_package_share_directory(include.package), 'launch', include.launch_file)
    return IncludeLaunchDescription(
        PythonLaunchDescriptionSource(path), launch_arguments=list(include.arguments.items())
    )


def node_actions(node: NodeProcess) -> list:
    """Return the launch_ros Node with the same parameter files (in order) and overrides.

    A node with `after_file` starts when a waiter process has seen the file (else the launch shuts
    down).
    """
    from launch.actions import ExecuteProcess, RegisterEventHandler, Shutdown
    from launch.event_handlers import OnProcessExit
    from launch_ros.actions import Node

    parameters: list = [str(f) for f in node.params_files]
    if node.parameters:
        parameters.append(dict(node.parameters))
    action = Node(
        package=node.package,
        executable=node.executable,
        name=node.name,
        output='screen',
        parameters=parameters,
        arguments=list(node.arguments),
    )
    if node.after_file is None:
        return [action]
    waiter = ExecuteProcess(
        cmd=[
            sys.executable,
            '-m',
            'gnfactor_bringup.process_graph',
            'wait',
            str(node.after_file),
            str(AFTER_FILE_TIMEOUT),
        ],
        name=f'wait_for_{os.path.basename(str(node.after_file))}',
        output='screen',
    )

    def on_exit(event, _context):
        if event.returncode == 0:
            return [action]
        return [Shutdown(reason=f'{node.executable} waited for {node.after_file} in vain')]

    return [waiter, RegisterEventHandler(OnProcessExit(target_action=waiter, on_exit=on_exit))]
