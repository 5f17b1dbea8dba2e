"""Topic names and types of an episode bag (docs/interfaces.md); no ROS, no rosbags.

`DEFAULT_TOPIC_TYPES`: what the recorder records by default (the interface contract);
`NERF_VIEW_TOPIC_TYPES`: the sim's neural-field ring views (`collect --nerf-views N`), recorded
as extra topics.
"""

from __future__ import annotations

from typing import Mapping

CAMERA_NS = '/camera/camera'
COLOR_TOPIC = f'{CAMERA_NS}/color/image_raw'
DEPTH_TOPIC = f'{CAMERA_NS}/aligned_depth_to_color/image_raw'
CAMERA_INFO_TOPIC = f'{CAMERA_NS}/color/camera_info'
JOINT_STATES_TOPIC = '/joint_states'
KEYFRAME_POSE_TOPIC = '/gnfactor/keyframe/pose'
KEYFRAME_GRIPPER_TOPIC = '/gnfactor/keyframe/gripper'
KEYFRAME_STATUS_TOPIC = '/gnfactor/keyframe/status'
INSTRUCTION_TOPIC = '/gnfactor/instruction'
EVENT_TOPIC = '/gnfactor/episode/event'

# The recorded topics of the interface contract and their types (docs/interfaces.md).
DEFAULT_TOPIC_TYPES: dict[str, str] = {
    COLOR_TOPIC: 'sensor_msgs/msg/Image',
    DEPTH_TOPIC: 'sensor_msgs/msg/Image',
    CAMERA_INFO_TOPIC: 'sensor_msgs/msg/CameraInfo',
    JOINT_STATES_TOPIC: 'sensor_msgs/msg/JointState',
    KEYFRAME_POSE_TOPIC: 'geometry_msgs/msg/PoseStamped',
    KEYFRAME_GRIPPER_TOPIC: 'sensor_msgs/msg/JointState',
    KEYFRAME_STATUS_TOPIC: 'action_msgs/msg/GoalStatus',
    INSTRUCTION_TOPIC: 'std_msgs/msg/String',
    EVENT_TOPIC: 'std_msgs/msg/String',
}
DEFAULT_TRANSIENT_LOCAL = (INSTRUCTION_TOPIC,)

# The sim's ring views: a keyframe set after each mark (view k has frame_id nerf_view_<k>) and,
# with the sim's nerf_observation_every, an observation set with every N-th camera frame, under
# that frame's stamp (frame_id nerf_obs_view_<k>).
KEYFRAME_SET_PREFIX = 'nerf_view_'
OBSERVATION_SET_PREFIX = 'nerf_obs_view_'
NERF_NS = '/sim/nerf_views'
NERF_COLOR_TOPIC = f'{NERF_NS}/color'
NERF_DEPTH_TOPIC = f'{NERF_NS}/depth'
NERF_CAMERA_INFO_TOPIC = f'{NERF_NS}/camera_info'
NERF_POSE_TOPIC = f'{NERF_NS}/pose'
NERF_VIEW_TOPIC_TYPES: dict[str, str] = {
    NERF_COLOR_TOPIC: 'sensor_msgs/msg/Image',
    NERF_DEPTH_TOPIC: 'sensor_msgs/msg/Image',
    NERF_CAMERA_INFO_TOPIC: 'sensor_msgs/msg/CameraInfo',
    NERF_POSE_TOPIC: 'geometry_msgs/msg/PoseStamped',
}


def topic_type_entries(types: Mapping[str, str]) -> list[str]:
    """Return the recorder's `topic_types` parameter ('topic=pkg/msg/Type' each) for `types`."""
    return [f'{topic}={msgtype}' for topic, msgtype in types.items()]
