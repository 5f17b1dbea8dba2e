"""Every launch file expands under the real `launch` / `launch_ros` API into nodes that exist.

Each installed launch file is loaded with launch's own PythonLaunchDescriptionSource and walked
as `ros2 launch` would, without starting processes: DeclareLaunchArgument, OpaqueFunction and
IncludeLaunchDescription are executed (so an include's required arguments are checked by
launch itself), every launch_ros Node has its substitutions performed (the executable is found
with launch_ros's ExecutableInPackage, which fails for a missing one) and every parameter file
it gets must exist; the waiter of a node that starts after a file is answered with a real
ProcessExited event (exit 0 starts the node, anything else shuts the launch down).

Where this runs: apt-installed ROS 2 Jazzy and the Docker image. The pip set-up has no `launch`
wheels, so there the module is skipped (the graph the launch files describe is tested without
launch in test_graph.py). It was run against launch and launch_ros from their jazzy branches
(docs/robot.md, "How the launch files were checked").

Substituted packages: xarm_controller, realsense2_camera and controller_manager are replaced,
where they are not installed, by a temporary ament prefix holding the same launch file names
(which declare, without defaults, the upstream arguments robot.launch.py must set, and record
what they were given) and a `spawner` that is never run. Where they are installed, the real
files are expanded instead.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

launch = pytest.importorskip(
    'launch',
    reason='launch is not installed (pip set-up: no wheels); '
    'runs with apt ROS 2 and in the Docker image',
)
launch_ros = pytest.importorskip('launch_ros', reason='launch_ros is not installed')

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory  # noqa: E402
from launch import LaunchContext, LaunchDescription  # noqa: E402
from launch.actions import (  # noqa: E402
    DeclareLaunchArgument,
    ExecuteProcess,
    IncludeLaunchDescription,
    OpaqueFunction,
    RegisterEventHandler,
    SetLaunchConfiguration,
    Shutdown,
)
from launch.events.process import ProcessExited  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
from launch.utilities import perform_substitutions  # noqa: E402
from launch_ros.actions import Node  # noqa: E402

SHARE = Path(get_package_share_directory('gnfactor_bringup'))
CHECKPOINT = (
    Path(get_package_share_directory('gnfactor_policy')) / 'checkpoints' / 'sim50_push_buttons'
)

# The upstream arguments robot.launch.py must set: xarm_controller/launch/
# _robot_ros2_control.launch.py reads robot_ip with no default; dof, robot_type, add_gripper
# and hw_ns select the xArm6/7 with the gripper, report_type dev its 100 Hz reports;
# realsense2_camera/launch/rs_launch.py's configurable_parameters give the 640x480x30 aligned
# streams.
SUBSTITUTES = {
    ('xarm_controller', '_robot_ros2_control.launch.py'): [
        'robot_ip',
        'dof',
        'robot_type',
        'add_gripper',
        'hw_ns',
        'report_type',
    ],
    ('realsense2_camera', 'rs_launch.py'): [
        'camera_name',
        'camera_namespace',
        'rgb_camera.color_profile',
        'depth_module.depth_profile',
        'align_depth.enable',
        'serial_no',
    ],
}
SUBSTITUTE_LAUNCH = """
import json
import os
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration

NAMES = {names!r}


def _record(context):
    with open({record!r}, 'a') as f:
        f.write(json.dumps([{key!r}, {{n: LaunchConfiguration(n).perform(context)
                                      for n in NAMES}}]) + '\\n')
    return []


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(n) for n in NAMES]
                             + [OpaqueFunction(function=_record)])
"""


def installed(package: str) -> bool:
    try:
        get_package_share_directory(package)
        return True
    except PackageNotFoundError:
        return False


@pytest.fixture
def upstream(tmp_path, monkeypatch):
    """Make a prefix with substitutes for the upstream packages not installed; their record file."""
    prefix, record = tmp_path / 'substitutes', tmp_path / 'includes.jsonl'
    substituted = []
    for (package, launch_file), names in SUBSTITUTES.items():
        if installed(package):
            continue
        (prefix / 'share/ament_index/resource_index/packages').mkdir(parents=True, exist_ok=True)
        (prefix / 'share/ament_index/resource_index/packages' / package).touch()
        (prefix / 'share' / package / 'launch').mkdir(parents=True)
        (prefix / 'share' / package / 'launch' / launch_file).write_text(
            SUBSTITUTE_LAUNCH.format(
                names=names, record=str(record), key=f'{package}/{launch_file}'
            )
        )
        substituted.append(package)
    if not installed('controller_manager'):
        (prefix / 'share/ament_index/resource_index/packages').mkdir(parents=True, exist_ok=True)
        (prefix / 'share/ament_index/resource_index/packages/controller_manager').touch()
        spawner = prefix / 'lib/controller_manager/spawner'
        spawner.parent.mkdir(parents=True)
        spawner.write_text('#!/bin/sh\nexit 1\n')  # never run: the walk starts no process
        spawner.chmod(0o755)
        substituted.append('controller_manager')
    monkeypatch.setenv(
        'AMENT_PREFIX_PATH', f'{prefix}{os.pathsep}{os.environ.get("AMENT_PREFIX_PATH", "")}'
    )
    return substituted, record


class Expansion:
    """What a launch file expands to: node argvs, include locations, waiters and handlers."""

    def __init__(self) -> None:
        self.nodes: list[list[str]] = []
        self.includes: list[str] = []
        self.waiters: list[ExecuteProcess] = []
        self.handlers: list = []

    def node(self, executable: str) -> list[str]:
        found = [argv for argv in self.nodes if Path(argv[0]).name == executable]
        assert len(found) == 1, f'{executable}: {len(found)} nodes'
        return found[0]


def walk(entities, context: LaunchContext, out: Expansion) -> None:
    for entity in entities:
        if isinstance(entity, Node):  # before ExecuteProcess: Node is one
            entity._perform_substitutions(context)
            out.nodes.append([perform_substitutions(context, part) for part in entity.cmd])
        elif isinstance(entity, ExecuteProcess):
            out.waiters.append(entity)
        elif isinstance(entity, RegisterEventHandler):
            out.handlers.append(entity.event_handler)
        elif isinstance(entity, IncludeLaunchDescription):
            included = entity.execute(context)  # loads the file: its path is known from here
            location = entity.launch_description_source.location
            out.includes.append(
                location if isinstance(location, str) else perform_substitutions(context, location)
            )
            walk(included, context, out)
        elif isinstance(entity, LaunchDescription):
            walk(entity.entities, context, out)
        elif isinstance(entity, (DeclareLaunchArgument, SetLaunchConfiguration, OpaqueFunction)):
            walk(entity.execute(context) or [], context, out)
        else:
            raise AssertionError(f'unexpected launch entity {entity!r}')


def expand(name: str, **arguments: str) -> Expansion:
    context = LaunchContext()
    for key, value in arguments.items():
        context.launch_configurations[key] = value
    path = SHARE / 'launch' / f'{name}.launch.py'
    description = PythonLaunchDescriptionSource(str(path)).get_launch_description(context)
    out = Expansion()
    walk(description.entities, context, out)
    return out


def parameters(argv: list[str]) -> dict:
    """Return the parameters a node's argv gives it: --params-file files in order, then -p."""
    values: dict = {}
    for flag, value in zip(argv, argv[1:]):
        if flag == '--params-file':
            assert Path(value).is_file(), f'parameter file {value} does not exist'
            # launch_ros dumps list parameters as tuples (!!python/tuple), which rcl's parser
            # reads as sequences: FullLoader reads them too.
            doc = yaml.load(Path(value).read_text(), Loader=yaml.FullLoader) or {}
            for section in doc.values():
                values.update(
                    {
                        k: list(v) if isinstance(v, tuple) else v
                        for k, v in section.get('ros__parameters', {}).items()
                    }
                )
    return values


def check_nodes(out: Expansion) -> None:
    assert out.nodes
    for argv in out.nodes:
        assert Path(argv[0]).is_file() and os.access(argv[0], os.X_OK), argv[0]
        parameters(argv)  # every parameter file exists


def test_sim_motion_expands_into_installed_nodes():
    out = expand('sim_motion', camera_profile='128x128')
    check_nodes(out)
    assert {Path(a[0]).name for a in out.nodes} == {'sim', 'state_publisher', 'trajectory'}
    assert parameters(out.node('sim'))['image_width'] == 128


def test_sim_policy_starts_the_voxelizer_only_after_the_calibration_file():
    out = expand('sim_policy', task='open_drawer')
    check_nodes(out)
    assert len(out.waiters) == len(out.handlers) == 1
    assert 'voxelizer' not in {Path(a[0]).name for a in out.nodes}
    waiter = out.waiters[0]
    context = LaunchContext()
    exited = {
        'action': waiter,
        'name': 'waiter',
        'cmd': ['wait'],
        'cwd': None,
        'env': None,
        'pid': 1,
    }
    started = out.handlers[0].handle(ProcessExited(returncode=0, **exited), context)
    later = Expansion()
    walk(started, context, later)
    assert [Path(a[0]).name for a in later.nodes] == ['voxelizer']
    assert parameters(later.nodes[0])['grid_size'] == 50
    failed = out.handlers[0].handle(ProcessExited(returncode=1, **exited), context)
    assert [type(a) for a in failed] == [Shutdown]


def test_robot_includes_the_drivers_and_starts_our_nodes(upstream, tmp_path):
    substituted, record = upstream
    calibration = tmp_path / 'cam.yaml'
    calibration.write_text('frame_id: link_base\n')
    out = expand(
        'robot',
        robot_ip='192.168.1.201',
        checkpoint=str(CHECKPOINT),
        calibration_file=str(calibration),
        instruction='push the lime button',
    )
    check_nodes(out)
    assert sorted(Path(p).name for p in out.includes) == [
        '_robot_ros2_control.launch.py',
        'rs_launch.py',
    ]
    assert out.node('spawner')[1:4] == [
        'xarm6_traj_controller',
        '--controller-manager',
        '/controller_manager',
    ]
    motion = parameters(out.node('trajectory'))
    assert motion['speed_scale'] == 0.25 and motion['confirm'] is True
    assert parameters(out.node('act'))['instruction'] == 'push the lime button'
    assert parameters(out.node('state_publisher'))['publish_robot'] is False
    if substituted:  # what the substitutes were given (the real files would not say)
        given = dict(json.loads(line) for line in record.read_text().splitlines())
        arm = given.get('xarm_controller/_robot_ros2_control.launch.py')
        if arm is not None:
            assert arm == {
                'robot_ip': '192.168.1.201',
                'dof': '6',
                'robot_type': 'xarm',
                'add_gripper': 'true',
                'hw_ns': 'xarm',
                'report_type': 'dev',
            }
        camera = given.get('realsense2_camera/rs_launch.py')
        if camera is not None:
            assert camera['rgb_camera.color_profile'] == '640,480,30'
            assert camera['align_depth.enable'] == 'true'


def test_robot_refuses_a_missing_argument_by_name(upstream, tmp_path):
    with pytest.raises(RuntimeError, match='robot.launch.py: argument robot_ip is required'):
        expand('robot', checkpoint=str(CHECKPOINT))


def test_collect_robot_expands(upstream, tmp_path):
    calibration, vr = tmp_path / 'cam.yaml', tmp_path / 'vr.yaml'
    calibration.write_text('frame_id: link_base\n')
    vr.write_text('{}\n')
    out = expand(
        'collect_robot',
        robot_ip='192.168.1.201',
        calibration_file=str(calibration),
        vr_calibration_file=str(vr),
        output_dir=str(tmp_path / 'episodes'),
    )
    check_nodes(out)
    assert {Path(a[0]).name for a in out.nodes} == {
        'spawner',
        'state_publisher',
        'servo',
        'vive',
        'teleop',
        'record',
    }
    assert parameters(out.node('servo'))['speed_scale'] == 0.25


def test_robot_motion_expands_without_a_calibration(upstream):
    out = expand('robot_motion', robot_ip='192.168.1.201')
    check_nodes(out)
    assert {Path(a[0]).name for a in out.nodes} == {'spawner', 'trajectory'}
    assert len(out.includes) == 2
