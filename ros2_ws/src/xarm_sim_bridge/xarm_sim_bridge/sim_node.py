"""`sim`: the pybullet xArm6, seen by the graph exactly as the xArm driver and a RealSense.

Publishes /joint_states and the realsense-ros camera topics, executes JointTrajectory messages
on the arm controller topic (Jazzy JTC rules), serves the gripper as xarm_api does (the
control_msgs/GripperCommand action `xarm_gripper/gripper_action`, xarm_gripper_driver), offers
/sim/reset, and runs the task suite: a JSON
request on /sim/episode builds (task, variation, seed); the instruction goes out on
/gnfactor/instruction, the expert's keyframes on /sim/expert_keyframes, success and task state on
/sim/task_state. With `nerf_views` > 0 it renders that many extra RGB-D views on a ring
around the workspace at each keyframe mark on /gnfactor/episode/event (or a request on
/sim/nerf_views/request) and publishes them on /sim/nerf_views/* (the neural-field targets,
frame_id nerf_view_<k>); with `nerf_observation_every` N > 0 also with every N-th camera frame of
an episode from its first, under that frame's stamp (frame_id nerf_obs_view_<k>: the views of an
observation's own moment).
Physics runs in its own thread (the only thread that touches pybullet); ROS callbacks only hand
it requests.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from control_msgs.action import GripperCommand
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from gnfactor_common.contract import (
    CAMERA_NAMESPACE,
    EPISODE_EVENT,
    GRIPPER_ACTION,
    INSTRUCTION,
    JOINT_STATES,
    XARM_GRIPPER_STATE_JOINTS,
    XARM_JOINT_STATES,
)
from gnfactor_common.dedicated_executor import DedicatedExecutorNode
from gnfactor_common.node_main import run_node
from gnfactor_common.parameters import declare_parameters
from gnfactor_common.qos import LATCHED, reliable
from gnfactor_common.stamps import time_msg

from .camera_model import PinholeCamera, look_at
from .joint_trajectory_follower import JointTrajectoryFollower, TrajectoryPoint, TrajectoryRejected
from .nerf_views import ring_cameras
from .sim_world import ARM_JOINTS, SimConfig, SimWorld
from .tasks import EpisodeRequest, TaskEpisode, parse_episode_request, start_episode
from .xarm_gripper_driver import XArmGripperDriverModel


def _seconds(duration) -> float:
    return duration.sec + duration.nanosec * 1e-9


#: `sim`'s parameters (config/sim.yaml), all read at start-up. Metres, radians, seconds, link_base.
SIM_PARAMETERS = {
    'control_period': (0.01, 'control and /joint_states period, s (100 Hz)'),
    'physics_timestep': (0.0025, 'physics step, s (4 per control period)'),
    'realtime': (
        True,
        'pace to the wall clock; false = sim time on /clock, as fast as max_speed allows '
        '(run the other nodes with use_sim_time:=true)',
    ),
    'max_speed': (
        0.0,
        'realtime false: at most this many sim seconds per wall second (0 = no limit). A sim '
        'running flat out takes the CPU that act and the voxelizer need on a small machine',
    ),
    'controller_name': ('xarm6_traj_controller', 'arm controller name'),
    'gripper_action_name': (GRIPPER_ACTION, "xarm_api's GripperCommand action server name"),
    'camera_namespace': (CAMERA_NAMESPACE, 'realsense-ros namespace of the camera'),
    'camera_rate': (30.0, 'RGB-D frame rate, Hz (0 = no camera)'),
    'image_width': (640, 'image width, px (640x480 and 128x128 profiles)'),
    'image_height': (480, 'image height, px'),
    'focal_length': (615.0, 'fx = fy, px (615 ~ D435 colour at 640x480)'),
    'camera_position': ([1.1, 0.0, 0.55], 'camera optical centre in link_base, m'),
    'camera_target': ([0.45, 0.0, 0.05], 'point the camera looks at, m'),
    'calibration_file': (
        '/tmp/gnfactor_sim/camera_calibration.yaml',
        'where to write the camera extrinsics (voxelizer input)',
    ),
    'camera_frame_id': ('camera_color_optical_frame', 'optical frame id'),
    'task': ('', "task episode to build at start-up ('' = empty table)"),
    'variation': (0, 'variation of that start-up episode'),
    'seed': (0, 'layout seed of that start-up episode'),
    'task_state_rate': (5.0, '/sim/task_state rate, Hz'),
    'nerf_views': (
        0,
        'extra RGB-D views rendered on a ring at each keyframe mark (neural-field '
        'targets; 0 = off)',
    ),
    'nerf_observation_every': (
        0,
        'also render the ring views with every N-th camera frame of an episode, from its first, '
        "under the frame's stamp (observation-time neural-field targets; 0 = keyframes only)",
    ),
    'nerf_image_size': ([128, 128], 'width, height of the ring views, px'),
    'nerf_focal_length': (110.0, 'fx = fy of the ring views, px'),
    'nerf_centre': ([0.45, 0.0, 0.1], 'point the ring views look at, m'),
    'nerf_radius': (0.7, 'ring radius about nerf_centre (horizontal), m'),
    'nerf_height': (0.5, 'height of the ring cameras above the table, m'),
    'calibration_board': (
        False,
        'hold a ChArUco board in the gripper (the hand-eye calibration '
        'target, xarm_sim_bridge.calibration_board)',
    ),
    'path_tolerance': (
        1.0,
        'constraints.<joint>.trajectory of the xArm JTC: hold when further '
        'from the trajectory, rad',
    ),
    'goal_tolerance': (0.01, 'constraints.<joint>.goal, rad'),
    'goal_time': (
        0.5,
        'constraints.goal_time: hold when not within the goal tolerance this long after the end, s',
    ),
}


class SimNode(Node):
    """The simulated robot and camera."""

    def __init__(self) -> None:
        super().__init__('sim')
        p = declare_parameters(self, SIM_PARAMETERS)
        self.control_period = p['control_period']
        physics_dt = p['physics_timestep']
        self.realtime = p['realtime']
        self.max_speed = p['max_speed']
        if not math.isfinite(self.max_speed) or self.max_speed < 0:
            raise ValueError(f'max_speed must be >= 0 (0 = no limit), got {self.max_speed}')
        controller = p['controller_name']
        self.arm_controller = controller
        gripper_action = p['gripper_action_name']
        ns = p['camera_namespace']
        self.camera_rate = p['camera_rate']
        width = p['image_width']
        height = p['image_height']
        focal = p['focal_length']
        eye = p['camera_position']
        target = p['camera_target']
        self.calibration_file = p['calibration_file']
        self.frame_id = p['camera_frame_id']
        start_task = p['task']
        start_variation = p['variation']
        start_seed = p['seed']
        self.task_state_period = 1.0 / p['task_state_rate']
        nerf_count = p['nerf_views']
        nerf_size = p['nerf_image_size']
        nerf_focal = p['nerf_focal_length']
        nerf_centre = p['nerf_centre']
        nerf_radius = p['nerf_radius']
        nerf_height = p['nerf_height']
        self.nerf_observation_every = int(p['nerf_observation_every'])
        if self.nerf_observation_every < 0:
            raise ValueError(
                f'nerf_observation_every must be >= 0, got {self.nerf_observation_every}'
            )
        self._episode_frames = 0  # camera frames since the episode was built
        self._observation_set_tick = -math.inf  # tick time of the last observation set

        self.camera = PinholeCamera.centred(width, height, focal, look_at(eye, target))
        self.nerf_cameras = ring_cameras(
            int(nerf_count),
            int(nerf_size[0]),
            int(nerf_size[1]),
            nerf_focal,
            nerf_centre,
            nerf_radius,
            nerf_height,
        )
        self.world = SimWorld(SimConfig(physics_timestep=physics_dt))
        if p['calibration_board']:
            from .calibration_board import attach_calibration_board

            attach_calibration_board(self.world)
        self.substeps = max(1, int(round(self.control_period / physics_dt)))
        names, q, _ = self.world.joint_state()
        # The xArm JTC's constraints (xarm_controller/config/xarm6_controllers.yaml).
        self.arm = JointTrajectoryFollower(
            ARM_JOINTS,
            q[:6],
            position_limits=self.world.arm_limits,
            path_tolerance=p['path_tolerance'],
            goal_tolerance=p['goal_tolerance'],
            goal_time=p['goal_time'],
        )
        self.gripper_driver = XArmGripperDriverModel()
        self._gripper_goals_started = 0
        self._write_calibration()

        camera_qos = reliable(depth=5)
        self.joint_pub = self.create_publisher(JointState, JOINT_STATES, reliable())
        self.tcp_pub = self.create_publisher(PoseStamped, '/sim/tcp_pose', reliable())
        self.color_pub = self.create_publisher(Image, f'{ns}/color/image_raw', camera_qos)
        self.depth_pub = self.create_publisher(
            Image, f'{ns}/aligned_depth_to_color/image_raw', camera_qos
        )
        self.info_pub = self.create_publisher(CameraInfo, f'{ns}/color/camera_info', camera_qos)
        self.clock_pub = None if self.realtime else self.create_publisher(Clock, '/clock', 10)
        # The controller's command topic on a node of its own (named as the controller, like
        # the JTC's), spun by its own thread: a command's arrival time, which decides its physics
        # tick, is then not delayed by gripper goals, services or the physics thread's GIL use.
        self.controller_listener = DedicatedExecutorNode(controller, self.context)
        self.controller_listener.node.create_subscription(
            JointTrajectory,
            f'/{controller}/joint_trajectory',
            lambda m, info: self._on_trajectory(m, info, self.arm, controller),
            reliable(),
        )
        self.controller_listener.start()
        # The gripper as xarm_api serves it: an action, its goals run in their own threads
        # (the driver detaches one per goal), and the gripper joints on <hw_ns>/joint_states.
        self.gripper_states_pub = self.create_publisher(JointState, XARM_JOINT_STATES, 10)
        self._gripper_requests: list = []
        self.gripper_server = ActionServer(
            self,
            GripperCommand,
            gripper_action,
            execute_callback=self._execute_gripper,
            goal_callback=self._accept_gripper_goal,
            cancel_callback=self._cancel_gripper_goal,
            callback_group=ReentrantCallbackGroup(),
        )
        # Until the first goal the driver reports the gripper at 2 Hz (its init loop).
        self.create_timer(0.5, self._gripper_init_report)
        self.create_service(Trigger, '/sim/reset', self._on_reset)
        self.instruction_pub = self.create_publisher(String, INSTRUCTION, LATCHED)
        self.expert_pub = self.create_publisher(String, '/sim/expert_keyframes', LATCHED)
        self.task_state_pub = self.create_publisher(String, '/sim/task_state', reliable())
        self.create_subscription(String, '/sim/episode', self._on_episode, LATCHED)
        self._nerf_requests = 0
        if self.nerf_cameras:
            # Rings go out in bursts, one per keyframe: keep many of them queued for a reliable
            # reader that falls behind (a loaded recorder), so a view is never overwritten
            # before it is acknowledged (25 rings of 128x128 views: a few MB).
            nerf_qos = reliable(depth=max(100, 25 * len(self.nerf_cameras)))
            self.nerf_pubs = tuple(
                self.create_publisher(cls, f'/sim/nerf_views/{name}', nerf_qos)
                for cls, name in (
                    (Image, 'color'),
                    (Image, 'depth'),
                    (CameraInfo, 'camera_info'),
                    (PoseStamped, 'pose'),
                )
            )
            self.create_subscription(String, EPISODE_EVENT, self._on_event, reliable())
            self.create_subscription(
                String, '/sim/nerf_views/request', lambda m: self._request_nerf_views(), reliable()
            )

        self._lock = threading.Lock()
        self._pending: list = []  # (follower, msg) received since the last control tick
        self._reset_request: threading.Event | None = None
        self._episode_request: EpisodeRequest | None = None
        self.episode: TaskEpisode | None = None
        self.episode_info: dict = {}
        self._episode_count = 0
        if start_task:
            try:
                self._episode_request = parse_episode_request(
                    json.dumps(
                        {'task': start_task, 'variation': start_variation, 'seed': start_seed}
                    ),
                    self._next_episode_id(),
                )
            except (KeyError, ValueError) as exc:
                self.get_logger().error(f'parameters task/variation/seed: {exc}; no episode')
        self.sim_time = 0.0
        self._tick_time = 0.0  # the physics tick's time on the stamp clock (s)
        self._wall_start = time.monotonic()
        self.stats = {'ticks': 0, 'frames': 0, 'behind': 0}
        self._running = True
        self.world_drive_position = 0.0
        self.failure: Exception | None = None
        self._thread = threading.Thread(target=self._loop, name='physics', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f'sim ready: {width}x{height} camera at {self.camera_rate} Hz on {ns}, '
            f'{self._pace()}, '
            f'calibration written to {self.calibration_file}'
        )

    def _pace(self) -> str:
        if self.realtime:
            return 'real time'
        if self.max_speed > 0:
            return f'at most {self.max_speed:g}x real time (/clock)'
        return 'faster than real time (/clock)'

    def _next_episode_id(self) -> str:
        self._episode_count += 1
        return str(self._episode_count)

    def _write_calibration(self) -> None:
        from gnfactor_perception.calibration import save_camera_extrinsics

        T = self.camera.T_base_optical
        path = Path(self.calibration_file)
        path.parent.mkdir(parents=True, exist_ok=True)
        # Written under a temporary name and renamed, so a reader never sees half a file.
        tmp = path.with_name(f'.{path.name}.{id(self)}.tmp')
        save_camera_extrinsics(
            tmp, T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist()
        )
        tmp.replace(path)

    # --- ROS callbacks (executor thread): queue work for the physics thread ---------------
    def _on_trajectory(
        self, msg: JointTrajectory, info: dict, follower: JointTrajectoryFollower, controller: str
    ) -> None:
        # When DDS received it (its own thread, no GIL needed), as a C++ controller would see it.
        dds_received = info.get('received_timestamp') or 0
        received = dds_received * 1e-9 if self.realtime and dds_received else self._receive_time()
        with self._lock:
            self._pending.append((follower, msg, controller, received))

    def _accept_gripper_goal(self, goal_request) -> GoalResponse:
        c = goal_request.command
        self.get_logger().info(
            f'Received gripper move goal request, position={c.position:f}, '
            f'max_effort={c.max_effort:f}'
        )
        return GoalResponse.ACCEPT  # xarm_api accepts every goal

    def _cancel_gripper_goal(self, goal_handle) -> CancelResponse:
        # xarm_api accepts the request and ignores it (its check is commented out): the move
        # goes on and the goal still succeeds.
        self.get_logger().info('Received request to cancel gripper move goal')
        return CancelResponse.ACCEPT

    def _gripper_init_report(self) -> None:
        if self._gripper_goals_started == 0:
            self._publish_gripper_states(float(self.world_drive_position))

    def _publish_gripper_states(self, position: float) -> None:
        # As the driver: six gripper joints at the drive position, velocity and effort NaN.
        msg = JointState(
            name=list(XARM_GRIPPER_STATE_JOINTS),
            position=[position] * 6,
            velocity=[float('nan')] * 6,
            effort=[float('nan')] * 6,
        )
        msg.header.stamp = time_msg(self.now())
        msg.header.frame_id = 'gripper-joint-state data'
        self.gripper_states_pub.publish(msg)

    def _execute_gripper(self, goal_handle) -> GripperCommand.Result:
        """Execute one goal, in its own executor thread.

        Start it in the physics thread, then relay the driver model's 10 Hz readings as feedback
        until its result.
        """
        self._gripper_goals_started += 1
        result = GripperCommand.Result()
        position = goal_handle.request.command.position
        if not math.isfinite(position):  # stricter than xarm_api, which would pass it on
            self.get_logger().error(f'gripper goal refused: position {position} is not finite')
            goal_handle.abort()
            result.position = float(self.world_drive_position)
            return result
        started: list = []
        received = self._receive_time()
        with self._lock:
            self._gripper_requests.append((position, started, received))
        goal = None
        while rclpy.ok(context=self.context) and self._running:
            with self._lock:
                goal = started[0] if started else None
                readings = self.gripper_driver.take_feedback(goal) if goal else []
                done = goal is not None and goal.done
            for reading in readings:
                goal_handle.publish_feedback(GripperCommand.Feedback(position=reading))
                self._publish_gripper_states(reading)
            if done:
                result.position = goal.result
                goal_handle.succeed()
                return result
            time.sleep(0.01)
        goal_handle.abort()
        return result

    def _on_episode(self, msg: String) -> None:
        try:
            request = parse_episode_request(msg.data, self._next_episode_id())
        except (KeyError, ValueError) as exc:
            self.get_logger().error(
                f'/sim/episode: {exc}; request ignored: {msg.data[:200]!r}',
                throttle_duration_sec=1.0,
            )
            self.task_state_pub.publish(
                String(
                    data=json.dumps({'error': f'/sim/episode: {exc}', 'request': msg.data[:200]})
                )
            )
            return
        with self._lock:
            self._episode_request = request

    def _on_event(self, msg: String) -> None:
        try:
            event = json.loads(msg.data)
        except json.JSONDecodeError:
            self.get_logger().warn(
                '/gnfactor/episode/event: not JSON; no NeRF views rendered',
                throttle_duration_sec=5.0,
            )
            return
        if isinstance(event, dict) and event.get('event') == 'keyframe':
            self._request_nerf_views()

    def _request_nerf_views(self) -> None:
        with self._lock:
            self._nerf_requests += 1

    def _on_reset(self, request, response):
        done = threading.Event()
        with self._lock:
            self._reset_request = done
        response.success = done.wait(timeout=5.0)
        response.message = 'reset to home' if response.success else 'physics thread did not answer'
        return response

    # --- physics thread -----------------------------------------------------------------------
    def now(self) -> float:
        """Return the controller time: sim time when not real time, else the node's (wall) clock."""
        return self.sim_time if not self.realtime else self.get_clock().now().nanoseconds * 1e-9

    def _receive_time(self) -> float:
        """Return when a command arrived, s on the ROS clock (-inf: apply at the next tick).

        In real time, a command takes effect at the first physics tick at or after its arrival,
        even when the physics thread runs that tick late: the simulated arm then moves as an
        unstarved controller would, and a starved process delays only the publishing.
        """
        return self.now() if self.realtime else -math.inf

    def _apply_pending(self, q: np.ndarray, v: np.ndarray, t: float) -> None:
        """Physics thread: apply the requests that arrived by tick time t (s, ROS clock)."""
        with self._lock:
            pending = [p for p in self._pending if p[3] <= t]
            self._pending = [p for p in self._pending if p[3] > t]
            gripper = [g for g in self._gripper_requests if g[2] <= t]
            self._gripper_requests = [g for g in self._gripper_requests if g[2] > t]
            reset, self._reset_request = self._reset_request, None
            episode, self._episode_request = self._episode_request, None
            nerf, self._nerf_requests = self._nerf_requests, 0
        if episode is not None:
            self._start_episode(episode)
            _, q, v = self.world.joint_state()
            self.arm.hold(q[:6])
        if reset is not None:
            self.world.reset()
            _, q, v = self.world.joint_state()
            self.arm.hold(q[:6])
            reset.set()
        for position, started, _ in gripper:
            goal, drive = self.gripper_driver.start(position, t)
            self.world.set_gripper_target(drive)
            started.append(goal)
        if nerf and self._observation_set_tick == t:
            # This tick's stamp is an observation set's already: one set per stamp (readers key
            # sets by stamp), so the keyframe set goes out at the next tick, 10 ms later.
            with self._lock:
                self._nerf_requests += nerf
        elif nerf:
            # Rendered here, between physics steps: every view shows the same instant.
            self._publish_nerf_views(time_msg(t))
        for follower, msg, controller, _ in pending:
            current, current_v = q[:6], v[:6]
            points = [
                TrajectoryPoint(
                    _seconds(pt.time_from_start),
                    np.asarray(pt.positions),
                    np.asarray(pt.velocities),
                    np.asarray(pt.accelerations),
                    np.asarray(pt.effort),
                )
                for pt in msg.points
            ]
            start = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            try:
                follower.set_trajectory(msg.joint_names, points, start, t, current, current_v)
            except TrajectoryRejected as exc:
                self.get_logger().error(f'/{controller}/joint_trajectory refused: {exc}')

    def _start_episode(self, request: EpisodeRequest) -> None:
        """Physics thread: arm home, previous objects removed, the requested episode built."""
        t0 = time.perf_counter()
        self.episode = start_episode(
            self.world,
            request.task,
            request.variation,
            request.seed,
            request.distractor_pool,
            request.counterpart,
        )
        self._episode_frames = 0
        self.episode_info = {
            'task': request.task,
            'variation': request.variation,
            'seed': request.seed,
            'episode_id': request.episode_id,
            'instruction': self.episode.instruction,
        }
        if request.distractor_pool:
            self.episode_info['distractor_pool'] = list(request.distractor_pool)
        if request.counterpart:  # "variation" stays the layout's; the instruction is another's
            self.episode_info['counterpart'] = True
            self.episode_info['instruction_variation'] = self.episode.variation
        keyframes = [k.as_dict() for k in self.episode.expert_keyframes(self.world)]
        self.instruction_pub.publish(String(data=self.episode.instruction))
        self.expert_pub.publish(
            String(data=json.dumps({**self.episode_info, 'keyframes': keyframes}))
        )
        self._publish_task_state()
        self.get_logger().info(
            f'episode {request.episode_id}: {request.task} variation {request.variation} seed '
            f'{request.seed} "{self.episode.instruction}" built in '
            f'{(time.perf_counter() - t0) * 1000:.0f} ms'
        )

    def _publish_task_state(self) -> None:
        if self.episode is None:
            return
        state = {
            **self.episode_info,
            'success': bool(self.episode.success(self.world)),
            'sim_time': round(self.sim_time, 3),
            # On the clock of the /joint_states stamps (sim time, or the wall clock in real time).
            'stamp': round(self._tick_time, 3),
            **self.episode.state(self.world),
        }
        self.task_state_pub.publish(String(data=json.dumps(state)))

    def _loop(self) -> None:
        try:
            self._run()
        except Exception as exc:  # noqa: BLE001 - a dying physics thread must say why
            if rclpy.ok(context=self.context) and self._running:
                # Without physics there are no /joint_states: a live process would look like a
                # robot that stopped reporting. End it (exit code 1) so supervisors notice.
                self.failure = exc
                self.get_logger().fatal(f'physics thread stopped: {exc!r}; shutting down')
                rclpy.try_shutdown(context=self.context)

    def _run(self) -> None:
        """Physics thread: one control tick per `control_period`.

        Each tick publishes the state at its tick time t, applies the commands that arrived by
        t, samples the controllers at t and steps to the next tick. In real time, t is the tick's
        schedule on the ROS (wall) clock, not when a starved thread got to run it: stamps say
        when a state was true, as a robot's do, and a state is never published before its time.
        """
        camera_period = 1.0 / self.camera_rate if self.camera_rate > 0 else None
        next_frame = 0.0
        next_state = 0.0
        next_tick = time.monotonic()
        ros_minus_monotonic = self.now() - next_tick
        while self._running and rclpy.ok(context=self.context):
            t = next_tick + ros_minus_monotonic if self.realtime else self.sim_time
            self._tick_time = t
            # Sim time starts at 0, the stamp ROS reads as "not set": nothing goes out at t = 0.
            if t > 0.0:
                if self.clock_pub is not None:
                    self.clock_pub.publish(Clock(clock=time_msg(t)))
                stamp = time_msg(t)
                self._publish_joint_state(stamp)
                if camera_period is not None and self.sim_time >= next_frame:
                    next_frame = max(next_frame + camera_period, self.sim_time - camera_period)
                    self._publish_camera(stamp)
                    self._observation_views(t, stamp)
            _, q, v = self.world.joint_state()
            self.world_drive_position = float(q[6])
            self._apply_pending(q, v, t)
            violation = self.arm.check_tolerances(t, q[:6])
            if violation:
                self.get_logger().error(f'{self.arm_controller}: {violation}')
            arm_q, arm_v = self.arm.sample(t)
            self.world.set_arm_targets(arm_q, arm_v)
            self.world.step(self.substeps)
            with self._lock:
                self.gripper_driver.poll(t, float(q[6]))
            self.sim_time += self.control_period
            if self.episode is not None:
                self.episode.update(self.world)
                if self.sim_time >= next_state:
                    next_state = self.sim_time + self.task_state_period
                    self._publish_task_state()
            self.stats['ticks'] += 1
            if self.realtime or self.max_speed > 0:
                next_tick += self.control_period / (1.0 if self.realtime else self.max_speed)
                delay = next_tick - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.1:  # far behind: don't try to catch up in a burst
                    self.stats['behind'] += 1
                    # Said, so that a loaded machine's effect on an episode can be told apart.
                    effect = (
                        'the clock jumps ahead, the controllers wait'
                        if self.realtime
                        else 'sim time runs slower'
                    )
                    self.get_logger().warn(
                        f'physics {-delay:.2f} s behind its pace: not caught up, {effect} '
                        f'({self.stats["behind"]} times so far)',
                        throttle_duration_sec=5.0,
                    )
                    scheduled = next_tick + ros_minus_monotonic
                    next_tick = time.monotonic()
                    if self.realtime:
                        ros_minus_monotonic = self.now() - next_tick
                        # The stamps jump ahead by the lag and physics does not, so the world
                        # paused: so do the controllers, or the arm's setpoint would jump ahead
                        # along its trajectory (a jerk that knocks what it pushes or drags).
                        lag = next_tick + ros_minus_monotonic - scheduled
                        self.arm.delay(lag)
                        with self._lock:
                            self.gripper_driver.delay(lag)

    def _publish_joint_state(self, stamp: Time) -> None:
        names, q, v = self.world.joint_state()
        msg = JointState(name=names, position=q.tolist(), velocity=v.tolist())
        msg.header.stamp = stamp
        self.joint_pub.publish(msg)
        T = self.world.tcp_pose()
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, 'link_base'
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = T[:3, 3].tolist()
        qx, qy, qz, qw = Rotation.from_matrix(T[:3, :3]).as_quat().tolist()
        pose.pose.orientation.x, pose.pose.orientation.y = qx, qy
        pose.pose.orientation.z, pose.pose.orientation.w = qz, qw
        self.tcp_pub.publish(pose)

    def _render_messages(
        self, cam: PinholeCamera, stamp: Time, frame_id: str
    ) -> tuple[Image, Image, CameraInfo]:
        """Render `cam`: rgb8 colour, 16UC1 depth (mm, 0 = none) and its CameraInfo."""
        rgb, depth_m = self.world.render(cam)
        depth_mm = np.round(depth_m * 1000.0).clip(0, 65535).astype(np.uint16)
        color = Image(height=cam.height, width=cam.width, encoding='rgb8', step=cam.width * 3)
        color.header.stamp, color.header.frame_id = stamp, frame_id
        color.data = rgb.tobytes()
        depth = Image(height=cam.height, width=cam.width, encoding='16UC1', step=cam.width * 2)
        depth.header = color.header
        depth.data = depth_mm.tobytes()
        info = CameraInfo(height=cam.height, width=cam.width, distortion_model='plumb_bob')
        info.header = color.header
        info.d = [0.0] * 5
        info.k = cam.K.reshape(-1).tolist()
        info.r = np.eye(3).reshape(-1).tolist()
        info.p = np.hstack([cam.K, np.zeros((3, 1))]).reshape(-1).tolist()
        return color, depth, info

    def _publish_camera(self, stamp: Time) -> None:
        color, depth, info = self._render_messages(self.camera, stamp, self.frame_id)
        self.color_pub.publish(color)
        self.depth_pub.publish(depth)
        self.info_pub.publish(info)
        self.stats['frames'] += 1

    def _observation_views(self, t: float, stamp: Time) -> None:
        """Physics thread, after a camera frame: the observation ring set when one is due."""
        n = self.nerf_observation_every
        if not n or not self.nerf_cameras or self.episode is None:
            return
        due = self._episode_frames % n == 0
        self._episode_frames += 1
        if due:
            self._publish_nerf_views(stamp, 'nerf_obs_view')
            self._observation_set_tick = t

    def _publish_nerf_views(self, stamp: Time, kind: str = 'nerf_view') -> None:
        """Physics thread: the ring views, one stamp; view k has frame_id <kind>_<k>."""
        color_pub, depth_pub, info_pub, pose_pub = self.nerf_pubs
        for k, cam in enumerate(self.nerf_cameras):
            color, depth, info = self._render_messages(cam, stamp, f'{kind}_{k}')
            pose = PoseStamped()
            pose.header.stamp, pose.header.frame_id = stamp, 'link_base'
            T = cam.T_base_optical
            p, o = pose.pose.position, pose.pose.orientation
            p.x, p.y, p.z = T[:3, 3].tolist()
            o.x, o.y, o.z, o.w = Rotation.from_matrix(T[:3, :3]).as_quat().tolist()
            # The pose first: a reader that has a view's image always has its pose already.
            pose_pub.publish(pose)
            info_pub.publish(info)
            depth_pub.publish(depth)
            color_pub.publish(color)
        self.stats['nerf_sets'] = self.stats.get('nerf_sets', 0) + 1

    @property
    def exit_code(self) -> int:
        """1 once the physics thread has died (run_node's exit code), else 0."""
        return 0 if self.failure is None else 1

    def shutdown(self) -> None:
        """Stop the physics thread and the pybullet client."""
        self._running = False
        self._thread.join(timeout=2.0)
        self.controller_listener.stop()
        self.world.close()


def main(args=None) -> int:
    """Entry point of `ros2 run xarm_sim_bridge sim`.

    Exits 1 when it cannot start or its physics thread died (supervisors and tests then notice).
    """
    # Gripper goals block their thread until done (as the driver's detached threads do).
    return run_node(SimNode, 'sim', args, threads=4)
