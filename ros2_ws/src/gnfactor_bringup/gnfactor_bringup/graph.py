"""Every node graph of this project, described once: which nodes, with which parameter files.

No rclpy and no `launch` here. A graph is data (`Graph`: `NodeProcess` entries and, for the
real robot, the upstream launch files it includes), built from string arguments by the
`GRAPHS` table. Three things run the same description, so they cannot drift:
- the launch files (`ros2 launch gnfactor_bringup <name>.launch.py`), through
  `gnfactor_bringup.launch_adapter`;
- the pip-only starter `ros2 run gnfactor_bringup graph <name> key:=value ...`;
- `evaluate`, `demo` and `collect`, whose sim workers take their nodes from the builders below.

Parameter files are layered like `--params-file` in order: each package's own defaults first,
then the graph's overlay (config/sim_policy.yaml or config/robot.yaml), then the per-run values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

from gnfactor_common.contract import KEYFRAME_BUDGET

from .process_graph import NodeProcess, share_path

#: The sim camera profiles: the RealSense-like 640x480 default, and GNFactor's 128x128 input.
CAMERA_PROFILES = ('640x480', '128x128')
#: realsense2_camera streams on the robot: colour and depth at 640x480, 30 Hz, depth aligned.
REALSENSE_PROFILE = '640,480,30'


class GraphError(ValueError):
    """An argument a graph cannot be built with (what was wrong, and which argument)."""


@dataclass(frozen=True)
class Argument:
    """One argument of a graph (a launch argument, `key:=value` for the pip starter)."""

    name: str
    default: str
    description: str


@dataclass(frozen=True)
class LaunchInclude:
    """An upstream launch file the graph includes: share/<package>/launch/<launch_file>."""

    package: str
    launch_file: str
    arguments: Mapping[str, str] = field(default_factory=dict)

    def command(self) -> str:
        """Return the `ros2 launch` line that starts it by hand."""
        args = ' '.join(f'{k}:={v}' for k, v in self.arguments.items())
        return f'ros2 launch {self.package} {self.launch_file} {args}'.rstrip()


@dataclass
class Graph:
    """The nodes to start (in order) and the upstream launch files to include first."""

    nodes: list[NodeProcess]
    includes: list[LaunchInclude] = field(default_factory=list)


@dataclass(frozen=True)
class GraphSpec:
    """A named graph: its arguments (with defaults) and the function that builds it."""

    name: str
    description: str
    arguments: tuple[Argument, ...]
    build: Callable[[dict[str, str]], Graph]

    def resolve(self, given: Mapping[str, str]) -> dict[str, str]:
        """Defaults filled in; GraphError for an argument this graph does not have."""
        known = {a.name: a.default for a in self.arguments}
        unknown = sorted(set(given) - set(known))
        if unknown:
            raise GraphError(
                f'graph {self.name} has no argument(s) {unknown}; it takes {sorted(known)}'
            )
        return {**known, **given}


def config(package: str, name: str) -> Path:
    """share/<package>/config/<name> (an installed parameter file)."""
    return share_path(package, 'config', name)


def _flag(args: Mapping[str, str], name: str) -> bool:
    value = str(args[name]).strip().lower()
    if value not in ('true', 'false'):
        raise GraphError(f'argument {name} must be true or false, got {args[name]!r}')
    return value == 'true'


def _number(args: Mapping[str, str], name: str, kind=float, low: float | None = None):
    try:
        value = kind(args[name])
    except ValueError:
        raise GraphError(f'argument {name} must be a {kind.__name__}, got {args[name]!r}') from None
    if low is not None and value < low:
        raise GraphError(f'argument {name} must be >= {low}, got {value}')
    return value


def _required(args: Mapping[str, str], name: str) -> str:
    value = str(args[name]).strip()
    if not value:
        raise GraphError(f'argument {name} is required ({name}:=...)')
    return value


def checkpoint_grid(checkpoint: str | Path) -> dict:
    """Read scene_bounds (m, link_base) and grid_size from a checkpoint's config.yaml.

    The voxelizer and act must use the checkpoint's grid. GraphError when it cannot be read.
    """
    import yaml

    path = Path(checkpoint).expanduser() / 'config.yaml'
    try:
        model = yaml.safe_load(path.read_text())['model']
        return {
            'scene_bounds': [float(v) for v in model['scene_bounds']],
            'grid_size': int(model['grid_size']),
        }
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
        raise GraphError(f'checkpoint {checkpoint}: cannot read its config.yaml ({exc})') from exc


# ------------------------------------------------------------------------------ node builders
def sim_node(
    calibration_file: str | Path,
    *,
    realtime: bool = False,
    max_speed: float = 0.0,
    camera_rate: float = 10.0,
    camera_profile: str = '128x128',
    nerf_views: int = 0,
    nerf_observation_every: int = 0,
    episode: Mapping[str, object] | None = None,
) -> NodeProcess:
    """Return the pybullet stand-in for the xArm driver and the RealSense.

    realtime false: faster than real time, publishing /clock, at most `max_speed` sim seconds per
    wall second (0 = no limit). It writes its camera calibration to
    `calibration_file`. nerf_views: ring views per keyframe mark; nerf_observation_every: also with
    every N-th camera frame (0 = keyframes only).
    """
    if camera_profile not in CAMERA_PROFILES:
        raise GraphError(f'camera_profile must be one of {CAMERA_PROFILES}, got {camera_profile!r}')
    files = [config('xarm_sim_bridge', 'sim.yaml')]
    if camera_profile == '128x128':
        files.append(config('xarm_sim_bridge', 'sim_128x128.yaml'))
    return NodeProcess(
        'xarm_sim_bridge',
        'sim',
        files,
        {
            'realtime': realtime,
            'max_speed': float(max_speed),
            'camera_rate': float(camera_rate),
            'nerf_views': int(nerf_views),
            'nerf_observation_every': int(nerf_observation_every),
            'calibration_file': str(calibration_file),
            **(episode or {}),
        },
    )


def state_publisher_node(
    calibration_file: str | Path, *, use_sim_time: bool, robot: bool = False
) -> NodeProcess:
    """Return the node publishing /tf, /tf_static and /robot_description for RViz.

    robot: only link_base -> camera_link (xarm_description's robot_state_publisher and
    realsense2_camera publish the rest).
    """
    parameters: dict[str, object] = {
        'use_sim_time': use_sim_time,
        'calibration_file': str(calibration_file),
    }
    if robot:
        parameters.update(publish_robot=False, camera_optical_frames=False)
    return NodeProcess(
        'xarm_sim_bridge',
        'state_publisher',
        [config('gnfactor_bringup', 'robot.yaml')] if robot else [],
        parameters,
    )


def trajectory_node(
    *, use_sim_time: bool, robot: Mapping[str, object] | None = None
) -> NodeProcess:
    """Return the motion node: keyframe -> IK -> Ruckig -> the arm's JointTrajectoryController.

    robot: the overlay config/robot.yaml (speed_scale 0.25, confirm) plus these per-run values.
    """
    files = [config('xarm_motion', 'trajectory.yaml')]
    if robot is not None:
        files.append(config('gnfactor_bringup', 'robot.yaml'))
    return NodeProcess(
        'xarm_motion', 'trajectory', files, {'use_sim_time': use_sim_time, **(robot or {})}
    )


def voxelizer_node(
    calibration_file: str | Path,
    grid: Mapping[str, object],
    *,
    use_sim_time: bool,
    wait_for_calibration: bool = False,
    robot: bool = False,
) -> NodeProcess:
    """Return the node turning RGB-D into the voxel cloud, in the checkpoint's grid.

    wait_for_calibration: start only once the file exists (the sim writes it at start-up).
    """
    files = [config('gnfactor_perception', 'voxelizer.yaml')]
    if robot:
        files.append(config('gnfactor_bringup', 'robot.yaml'))
    return NodeProcess(
        'gnfactor_perception',
        'voxelizer',
        files,
        {'use_sim_time': use_sim_time, 'calibration_files': [str(calibration_file)], **grid},
        after_file=calibration_file if wait_for_calibration else None,
    )


def act_node(
    checkpoint: str | Path,
    grid: Mapping[str, object],
    *,
    use_sim_time: bool,
    keyframe_budget: int,
    overlay: str = 'sim_policy.yaml',
    extra: Mapping[str, object] | None = None,
) -> NodeProcess:
    """Return the policy node, with the checkpoint's grid and the overlay (sim_policy or robot)."""
    return NodeProcess(
        'gnfactor_policy',
        'act',
        [config('gnfactor_policy', 'act.yaml'), config('gnfactor_bringup', overlay)],
        {
            'use_sim_time': use_sim_time,
            'checkpoint': str(checkpoint),
            'keyframe_budget': int(keyframe_budget),
            **grid,
            **(extra or {}),
        },
    )


# ------------------------------------------------------------------------------ sim graphs
def shipped_checkpoint(task: str) -> Path:
    """Return the checkpoint gnfactor_policy installs for `task`: .../checkpoints/sim50_<task>."""
    return share_path('gnfactor_policy', 'checkpoints', f'sim50_{task}')


def shipped_tasks(root: Path | None = None) -> dict[Path, list[str]]:
    """Every checkpoint installed under `root` (gnfactor_policy's checkpoints) -> its trained tasks.

    The tasks come from each checkpoint's model card; a directory without a readable card is left
    out (nothing says what it was trained on).
    """
    from gnfactor_policy.card import read_checkpoint_card

    root = share_path('gnfactor_policy', 'checkpoints') if root is None else Path(root)
    out = {}
    for d in sorted(p for p in root.iterdir() if (p / 'manifest.json').is_file()):
        try:
            card, _ = read_checkpoint_card(d)
        except (OSError, ValueError):
            continue
        if card is not None:
            out[d] = card.task_names()
    return out


def checkpoint_for_task(task: str, multitask: bool = False, root: Path | None = None) -> Path:
    """Return the installed checkpoint trained on `task` (GraphError when none is).

    A single-task checkpoint is preferred; with `multitask` the one trained on the most tasks.
    """
    found = {d: tasks for d, tasks in shipped_tasks(root).items() if task in tasks}
    if not found:
        every = sorted({t for tasks in shipped_tasks(root).values() for t in tasks})
        raise GraphError(f'no installed checkpoint was trained on {task!r} (they cover {every})')
    sign = -1 if multitask else 1
    return min(found, key=lambda d: (sign * len(found[d]), d.name))


def sim_policy_nodes(
    checkpoint: str | Path,
    calibration_file: str | Path,
    *,
    realtime: bool,
    camera_rate: float,
    keyframe_budget: int,
    episode: Mapping[str, object] | None = None,
    max_speed: float = 0.0,
    precision: str | None = None,
) -> list[NodeProcess]:
    """Return sim + trajectory + voxelizer + act: the policy graph of evaluate, demo, the launch.

    max_speed: realtime false, the sim's limit in sim seconds per wall second (0 = none);
    precision: act's (None: act.yaml's, 'auto').
    """
    grid = checkpoint_grid(checkpoint)
    return [
        sim_node(
            calibration_file,
            realtime=realtime,
            max_speed=max_speed,
            camera_rate=camera_rate,
            episode=episode,
        ),
        trajectory_node(use_sim_time=not realtime),
        voxelizer_node(
            calibration_file, grid, use_sim_time=not realtime, wait_for_calibration=True
        ),
        act_node(
            checkpoint,
            grid,
            use_sim_time=not realtime,
            keyframe_budget=keyframe_budget,
            extra=None if precision is None else {'precision': precision},
        ),
    ]


def _sim_policy(args: dict[str, str]) -> Graph:
    realtime = _flag(args, 'realtime')
    checkpoint = args['checkpoint'] or str(shipped_checkpoint(args['task']))
    nodes = sim_policy_nodes(
        checkpoint,
        args['calibration_file'],
        realtime=realtime,
        camera_rate=_number(args, 'camera_rate', float, 0.1),
        keyframe_budget=_number(args, 'keyframe_budget', int, 1),
        episode={
            'task': args['task'],
            'variation': _number(args, 'variation', int, 0),
            'seed': _number(args, 'seed', int, 0),
        },
    )
    nodes.insert(1, state_publisher_node(args['calibration_file'], use_sim_time=not realtime))
    return Graph(nodes)


def _sim_motion(args: dict[str, str]) -> Graph:
    realtime = _flag(args, 'realtime')
    return Graph(
        [
            sim_node(
                args['calibration_file'],
                realtime=realtime,
                camera_rate=30.0,
                camera_profile=args['camera_profile'],
            ),
            state_publisher_node(args['calibration_file'], use_sim_time=not realtime),
            trajectory_node(use_sim_time=not realtime),
        ]
    )


# ------------------------------------------------------------------------------ robot graphs
def _robot_common(args: dict[str, str]) -> tuple[list[LaunchInclude], dict[str, object], int]:
    """Return the upstream drivers and the robot values of the motion nodes.

    The drivers: xarm_ros2's ros2_control bringup with the arm's JointTrajectoryController, and
    realsense2_camera.
    """
    dof = _number(args, 'dof', int)
    if dof not in (6, 7):
        raise GraphError(f'argument dof must be 6 or 7 (xArm6, xArm7), got {dof}')
    urdf = args['urdf_path'].strip()
    if dof == 7 and not urdf:
        raise GraphError(
            'dof:=7 needs urdf_path:= the xArm7 URDF with the gripper (only the '
            "xArm6's ships here; docs/robot.md says how to write it with xacro)"
        )
    if urdf and not Path(urdf).expanduser().is_file():
        raise GraphError(f'urdf_path {urdf}: no such file')
    motion = {
        'arm_joints': [f'joint{i}' for i in range(1, dof + 1)],
        'controller_name': f'xarm{dof}_traj_controller',
        'urdf_path': urdf,
        'speed_scale': _number(args, 'speed_scale', float, 0.0),
    }
    if not 0.0 < motion['speed_scale'] <= 1.0:
        raise GraphError(f'argument speed_scale must be in (0, 1], got {motion["speed_scale"]}')
    includes = []
    if _flag(args, 'launch_drivers'):
        includes = [
            # xarm_controller/launch/_robot_ros2_control.launch.py (xarm_ros2, jazzy): the
            # UFRobotSystemHardware ros2_control node, robot_state_publisher, and
            # joint_state_publisher merging <hw_ns>/joint_states (arm and gripper) into
            # /joint_states, as xarm6_control_rviz_display.launch.py includes it. report_type
            # dev: the driver reports (xarm/joint_states) at 100 Hz, not the 5 Hz of 'normal'
            # (xarm_ros ReadMe, "report_type argument"), which joint_state_publisher would
            # re-stamp at 10 Hz as if fresh.
            LaunchInclude(
                'xarm_controller',
                '_robot_ros2_control.launch.py',
                {
                    'robot_ip': _required(args, 'robot_ip'),
                    'dof': str(dof),
                    'robot_type': 'xarm',
                    'add_gripper': 'true',
                    'hw_ns': 'xarm',
                    'report_type': 'dev',
                },
            ),
            LaunchInclude(
                'realsense2_camera',
                'rs_launch.py',
                {
                    'camera_name': 'camera',
                    'camera_namespace': 'camera',
                    'rgb_camera.color_profile': REALSENSE_PROFILE,
                    'depth_module.depth_profile': REALSENSE_PROFILE,
                    'align_depth.enable': 'true',
                    'serial_no': args['camera_serial'] or "''",
                },
            ),
        ]
    return includes, motion, dof


def _spawner(dof: int) -> NodeProcess:
    # The arm's JointTrajectoryController, spawned as xarm_moveit_config's
    # _robot_moveit_realmove.launch.py does (its controllers: xarm_controller/config).
    return NodeProcess(
        'controller_manager',
        'spawner',
        arguments=[f'xarm{dof}_traj_controller', '--controller-manager', '/controller_manager'],
    )


def _calibration(args: Mapping[str, str]) -> str:
    path = Path(_required(args, 'calibration_file')).expanduser()
    if not path.is_file():
        raise GraphError(
            f'calibration_file {path}: no such file (run `ros2 run '
            'gnfactor_perception calibrate` first: docs/calibration.md)'
        )
    return str(path)


def _robot(args: dict[str, str]) -> Graph:
    includes, motion, dof = _robot_common(args)
    calibration = _calibration(args)
    checkpoint = Path(_required(args, 'checkpoint')).expanduser()
    grid = checkpoint_grid(checkpoint)
    motion.update(dry_run=_flag(args, 'dry_run'), confirm=_flag(args, 'confirm'))
    nodes = ([_spawner(dof)] if includes else []) + [
        state_publisher_node(calibration, use_sim_time=False, robot=True),
        voxelizer_node(calibration, grid, use_sim_time=False, robot=True),
        trajectory_node(use_sim_time=False, robot=motion),
        act_node(
            checkpoint,
            grid,
            use_sim_time=False,
            overlay='robot.yaml',
            keyframe_budget=_number(args, 'keyframe_budget', int, 1),
            extra={'device': args['device'], 'instruction': args['instruction']},
        ),
    ]
    return Graph(nodes, includes)


def _robot_motion(args: dict[str, str]) -> Graph:
    includes, motion, dof = _robot_common(args)
    motion.update(dry_run=_flag(args, 'dry_run'), confirm=_flag(args, 'confirm'))
    return Graph(
        ([_spawner(dof)] if includes else []) + [trajectory_node(use_sim_time=False, robot=motion)],
        includes,
    )


def _collect_robot(args: dict[str, str]) -> Graph:
    includes, motion, dof = _robot_common(args)
    calibration = _calibration(args)
    vr = Path(_required(args, 'vr_calibration_file')).expanduser()
    if not vr.is_file():
        raise GraphError(
            f'vr_calibration_file {vr}: no such file (run `ros2 run vive_teleop calibrate` first)'
        )
    teleop = [config('vive_teleop', 'teleop.yaml'), config('gnfactor_bringup', 'robot.yaml')]
    nodes = ([_spawner(dof)] if includes else []) + [
        state_publisher_node(calibration, use_sim_time=False, robot=True),
        NodeProcess(
            'xarm_motion',
            'servo',
            [
                config('xarm_motion', 'trajectory.yaml'),
                config('xarm_motion', 'servo.yaml'),
                config('gnfactor_bringup', 'robot.yaml'),
            ],
            motion,
        ),
        NodeProcess('vive_teleop', 'vive', teleop, {'device': args['vive_device']}),
        NodeProcess('vive_teleop', 'teleop', teleop, {'vr_calibration_file': str(vr)}),
        NodeProcess(
            'gnfactor_episodes',
            'record',
            [config('gnfactor_episodes', 'record.yaml')],
            {'output_dir': _required(args, 'output_dir'), 'camera_calibration_file': calibration},
        ),
    ]
    return Graph(nodes, includes)


_SIM_CALIBRATION = Argument(
    'calibration_file',
    '/tmp/gnfactor_sim/camera_calibration.yaml',
    'where the sim writes its camera calibration (the voxelizer and state_publisher read it)',
)
_REALTIME = Argument(
    'realtime', 'true', 'true: wall-clock pace; false: as fast as the CPU allows, on /clock'
)
_ROBOT = (
    Argument('robot_ip', '', "REQUIRED with launch_drivers: the xArm controller box's IP"),
    Argument('dof', '6', '6 (xArm6) or 7 (xArm7)'),
    Argument('urdf_path', '', "the arm's URDF with the gripper for IK ('' = the shipped xArm6)"),
    Argument(
        'calibration_file',
        '~/.gnfactor/camera_calibration.yaml',
        'hand-eye calibration (link_base <- colour optical frame) from `calibrate`',
    ),
    Argument('camera_serial', '', "RealSense serial number ('' = the only one connected)"),
    Argument('speed_scale', '0.25', 'fraction of the joint velocity/acceleration/jerk limits'),
    Argument(
        'launch_drivers',
        'true',
        'include xarm_ros2 and realsense2_camera (false: they run '
        'already, e.g. on another machine)',
    ),
)

#: Every graph, by name (the launch files and the pip starter take them from here).
GRAPHS: dict[str, GraphSpec] = {
    spec.name: spec
    for spec in (
        GraphSpec(
            'sim_motion',
            'sim + state_publisher + trajectory (motion only, for RViz)',
            (
                Argument('camera_profile', '640x480', "the sim camera: '640x480' or '128x128'"),
                _REALTIME,
                _SIM_CALIBRATION,
            ),
            _sim_motion,
        ),
        GraphSpec(
            'sim_policy',
            'sim + state_publisher + trajectory + voxelizer + act: the main '
            "job's graph, kept running (publish on /gnfactor/instruction)",
            (
                Argument('task', 'push_buttons', 'the sim task (`tasks` lists them)'),
                Argument('variation', '1', 'task variation'),
                Argument('seed', '100000', 'layout seed'),
                Argument(
                    'checkpoint', '', "checkpoint directory ('' = the one shipped for the task)"
                ),
                Argument('camera_rate', '10.0', 'sim camera rate, Hz'),
                Argument('keyframe_budget', str(KEYFRAME_BUDGET), 'keyframes per episode'),
                _REALTIME,
                _SIM_CALIBRATION,
            ),
            _sim_policy,
        ),
        GraphSpec(
            'robot',
            'the real xArm and RealSense (xarm_ros2, realsense2_camera) with '
            'state_publisher, voxelizer, trajectory and act',
            _ROBOT
            + (
                Argument('checkpoint', '', 'REQUIRED: the policy checkpoint directory'),
                Argument(
                    'instruction',
                    '',
                    "start an episode with it once act is ready ('' = wait for "
                    '/gnfactor/instruction)',
                ),
                Argument('device', 'cuda', "act's torch device: cpu, cuda, cuda:N"),
                Argument('keyframe_budget', str(KEYFRAME_BUDGET), 'keyframes per episode'),
                Argument('dry_run', 'false', 'plan and show every keyframe, never move'),
                Argument('confirm', 'true', 'each keyframe waits for /trajectory/confirm or Enter'),
            ),
            _robot,
        ),
        GraphSpec(
            'robot_motion',
            'the real xArm and RealSense with trajectory only: for '
            '`calibrate` (which needs no calibration yet) and for jogging with keyframes',
            tuple(a for a in _ROBOT if a.name != 'calibration_file')
            + (
                Argument('dry_run', 'false', 'plan and show every keyframe, never move'),
                Argument('confirm', 'true', 'each keyframe waits for /trajectory/confirm or Enter'),
            ),
            _robot_motion,
        ),
        GraphSpec(
            'collect_robot',
            'the real xArm and RealSense with vive, teleop, servo and record, for demonstrations',
            _ROBOT
            + (
                Argument(
                    'vr_calibration_file',
                    '~/.gnfactor/vr_calibration.yaml',
                    'VIVE -> robot calibration from `ros2 run vive_teleop calibrate`',
                ),
                Argument('vive_device', 'openvr', 'openvr (a VIVE through SteamVR) or replay'),
                Argument(
                    'output_dir', '~/gnfactor_episodes', 'where record writes the episode bags'
                ),
            ),
            _collect_robot,
        ),
    )
}


def build(name: str, given: Mapping[str, str]) -> Graph:
    """Build the graph `name` for these arguments; GraphError says what was wrong."""
    if name not in GRAPHS:
        raise GraphError(f'no graph {name!r}; there are {sorted(GRAPHS)}')
    spec = GRAPHS[name]
    return spec.build(spec.resolve(given))
