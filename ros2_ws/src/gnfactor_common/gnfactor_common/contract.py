"""The names and constants the nodes agree on: docs/interfaces.md, as code (no ROS imports).

Frames and units: metres, radians, seconds; poses in `BASE_FRAME` (link_base). Topic names are
absolute, as realsense2_camera, xarm_ros2 and this project's nodes use them.
"""

from __future__ import annotations

# --- frames ---------------------------------------------------------------------------------
BASE_FRAME = 'link_base'
TCP_FRAME = 'link_tcp'

# --- joints and the gripper -----------------------------------------------------------------
XARM6_JOINTS = ('joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6')
#: The UFACTORY gripper's driven joint; its five mimic joints follow it.
GRIPPER_JOINT = 'drive_joint'
#: drive_joint position of the open and the fully closed gripper, rad (xarm_api's 850 .. 0).
GRIPPER_OPEN = 0.0
GRIPPER_CLOSED = 0.85
#: The gripper joints xarm_api publishes on <hw_ns>/joint_states (xarm_params.yaml's
#: xarm_gripper.joint_names), all at the drive position, velocity and effort NaN.
XARM_GRIPPER_STATE_JOINTS = (
    'drive_joint',
    'left_finger_joint',
    'left_inner_knuckle_joint',
    'right_outer_knuckle_joint',
    'right_finger_joint',
    'right_inner_knuckle_joint',
)

# --- the policy episode -------------------------------------------------------------------------
#: Keyframes per policy episode before it ends (act's keyframe_budget, evaluate's and the graphs'
#: default): every success rate this project publishes was measured with it.
KEYFRAME_BUDGET = 8

# --- robot and camera topics (the real drivers' names) --------------------------------------
JOINT_STATES = '/joint_states'
XARM_JOINT_STATES = '/xarm/joint_states'
GRIPPER_ACTION = '/xarm_gripper/gripper_action'
CAMERA_NAMESPACE = '/camera/camera'
COLOR_IMAGE = CAMERA_NAMESPACE + '/color/image_raw'
COLOR_CAMERA_INFO = CAMERA_NAMESPACE + '/color/camera_info'
ALIGNED_DEPTH_IMAGE = CAMERA_NAMESPACE + '/aligned_depth_to_color/image_raw'
DIAGNOSTICS = '/diagnostics'

# --- this project's topics and services -----------------------------------------------------
INSTRUCTION = '/gnfactor/instruction'
ESTOP = '/gnfactor/estop'
KEYFRAME_POSE = '/gnfactor/keyframe/pose'
KEYFRAME_GRIPPER = '/gnfactor/keyframe/gripper'
KEYFRAME_STATUS = '/gnfactor/keyframe/status'
EPISODE_EVENT = '/gnfactor/episode/event'
POLICY_EPISODE = '/gnfactor/policy/episode'
POLICY_MARKERS = '/gnfactor/policy/markers'
VOXELS = '/gnfactor/voxels'
PLANNED_PATH = '/gnfactor/motion/planned_path'
SERVO_TARGET = '/gnfactor/servo/target'
SERVO_GRIPPER = '/gnfactor/servo/gripper'
RECORDER_START = '/recorder/start'
RECORDER_STOP = '/recorder/stop'
RECORDER_DISCARD = '/recorder/discard'
RECORDER_METADATA = '/recorder/metadata'
