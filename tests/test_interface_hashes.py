"""control_msgs and tf2_msgs as installed here carry upstream Jazzy's types, hash for hash.

In the pip set-up these packages are built from interfaces_pip/ (no wheels exist); with apt ROS
they are ros-jazzy-control-msgs / ros-jazzy-tf2-msgs. Either way a type whose RIHS01 hash differs
from upstream's cannot talk to the real xArm driver or to tf2, so every type is checked here:

- expected: rosbags hashes the upstream field lists written out below (control_msgs and
  tf2_msgs, jazzy branches), expanded into the action's derived types the way rosidl does; its
  ROS2_JAZZY store supplies the upstream types they use (geometry_msgs, trajectory_msgs, ...).
  These agree with the literal hashes found in upstream-generated code (UPSTREAM_LITERAL).
- built: what rosidl wrote into share/<pkg>/{msg,action}/*.json (the type and every type it
  references, geometry_msgs/msg/TransformStamped among them), and what the C type support hands
  the middleware (<pkg>__<kind>__<Type>__get_type_hash in lib<pkg>__rosidl_generator_c.so).

Hashes do not cover constants or default values, so those are compared separately, and an
action round trip and a CDR cross-check show the generated type support works.
"""

from __future__ import annotations

import ctypes
import json
import time
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

PACKAGES = ('control_msgs', 'tf2_msgs')
ROOT = Path(__file__).resolve().parents[1]

# Upstream field lists (names, types, order, constants); comments left out. Bare type names in an
# .action mean <pkg>/msg/<Name>, as in rosidl.
UPSTREAM_MSGS = {
    'control_msgs/msg/GripperCommand': """
float64 position
float64 max_effort
""",
    'control_msgs/msg/JointTolerance': """
string name
float64 position
float64 velocity
float64 acceleration
""",
    'control_msgs/msg/JointComponentTolerance': """
uint16 X_AXIS=1
uint16 Y_AXIS=2
uint16 Z_AXIS=3
uint16 TRANSLATION=4
uint16 ROTATION=5
string joint_name
uint16 component
float64 position
float64 velocity
float64 acceleration
""",
    'tf2_msgs/msg/TFMessage': """
geometry_msgs/TransformStamped[] transforms
""",
}
UPSTREAM_ACTIONS = {
    'control_msgs/action/GripperCommand': """
GripperCommand command
---
float64 position
float64 effort
bool stalled
bool reached_goal
---
float64 position
float64 effort
bool stalled
bool reached_goal
""",
    'control_msgs/action/FollowJointTrajectory': """
trajectory_msgs/JointTrajectory trajectory
trajectory_msgs/MultiDOFJointTrajectory multi_dof_trajectory
JointTolerance[] path_tolerance
JointComponentTolerance[] component_path_tolerance
JointTolerance[] goal_tolerance
JointComponentTolerance[] component_goal_tolerance
builtin_interfaces/Duration goal_time_tolerance
---
int32 error_code
int32 SUCCESSFUL = 0
int32 INVALID_GOAL = -1
int32 INVALID_JOINTS = -2
int32 OLD_HEADER_TIMESTAMP = -3
int32 PATH_TOLERANCE_VIOLATED = -4
int32 GOAL_TOLERANCE_VIOLATED = -5
string error_string
---
std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint desired
trajectory_msgs/JointTrajectoryPoint actual
trajectory_msgs/JointTrajectoryPoint error
string[] multi_dof_joint_names
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_desired
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_actual
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
""",
}
# Upstream defines no default values in any of these types.
UPSTREAM_DEFAULTS: dict[tuple[str, str], str] = {}

# Literal hashes from upstream-generated code (rosidl's *__description.c / *__struct.h of
# control_msgs, public Jazzy type tables for tf2_msgs and geometry_msgs).
UPSTREAM_LITERAL = {
    'tf2_msgs/msg/TFMessage': (
        'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
    ),
    'geometry_msgs/msg/TransformStamped': (
        'RIHS01_0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206'
    ),
    'std_msgs/msg/Header': (
        'RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01'
    ),
    'control_msgs/msg/GripperCommand': (
        'RIHS01_57eb8f326c9889ca8bb34ead82cc94cc09bf6bc5c3b6c09546dca3a00b589890'
    ),
    'control_msgs/msg/JointTolerance': (
        'RIHS01_c254f9cece0f3b733017b6990fd46d1326e25242d6b8844398c97d9a88e7d648'
    ),
    'control_msgs/msg/JointComponentTolerance': (
        'RIHS01_739ea7566931944d33830fa10f1bf5e7a7fbdc3172bce7a7eaac642bd6e3ffa4'
    ),
    'control_msgs/action/GripperCommand': (
        'RIHS01_e17c0e644eccf14bea84a0a93e0977182872c2eb7873ca6694900059b46dbc84'
    ),
    'control_msgs/action/GripperCommand_Goal': (
        'RIHS01_607d9f41eb241e1922e90f02125e87ae6bfb78f7f64a71dc92630263d01f8b6d'
    ),
    'control_msgs/action/GripperCommand_Result': (
        'RIHS01_bf512d5aa6a0e4fe4d8be22b2ec4a1973c3d250fa1f65e47450322c25c45c0a0'
    ),
    'control_msgs/action/GripperCommand_Feedback': (
        'RIHS01_8f7c520077bab528bb9161ee3b83c81eee1f8aecadb8922ce82c79d667a819c4'
    ),
    'control_msgs/action/GripperCommand_SendGoal': (
        'RIHS01_6bf8cc4ce80cd499e7dd3258c03c50c3fa6672b469ff8355339ef1df77fcd212'
    ),
    'control_msgs/action/GripperCommand_GetResult': (
        'RIHS01_7e60a7606063d4a2728d21badac099e68b734a196ac3ab42d1d4c668eb0bb3cd'
    ),
    'control_msgs/action/GripperCommand_FeedbackMessage': (
        'RIHS01_392ff03fcd872f9dc2405cbeb2897fcf011ad9998458b6aa85c603b8a49e431d'
    ),
    'control_msgs/action/FollowJointTrajectory': (
        'RIHS01_738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6'
    ),
    'control_msgs/action/FollowJointTrajectory_Goal': (
        'RIHS01_8a9060704b269608f5a340934cc26e66869dd14bdac29e2e7fd9ec8b9882d205'
    ),
    'control_msgs/action/FollowJointTrajectory_Result': (
        'RIHS01_8002e99ed2c14c6faa522f2a93c26d744c5982f254f9e98ff9c6f19789bdb220'
    ),
    'control_msgs/action/FollowJointTrajectory_Feedback': (
        'RIHS01_3fd0aaecf71725121ae1ff7f01098a5e0da581e672be18a6b2c286cb43d96b49'
    ),
    'control_msgs/action/FollowJointTrajectory_SendGoal': (
        'RIHS01_b13789dddc325a7a962825c45e28c77d37237ec129dd0c34dc5994562938c57f'
    ),
    'control_msgs/action/FollowJointTrajectory_GetResult': (
        'RIHS01_e3ceb38e3e1867c8dc0f46014df26e90eb93422f27e9e97f936e07f94be4bc8b'
    ),
}


def _msg_namespace(typesdict: dict, pkg: str) -> dict:
    """Resolve bare names the way rosidl does in an .action: <pkg>/msg/<Name>.

    rosbags would take <pkg>/action/<Name>.
    """

    def fix(node):
        kind, rest = node
        if kind == Nodetype.NAME:
            if rest.startswith(f'{pkg}/action/'):
                rest = f'{pkg}/msg/{rest.rsplit("/", 1)[1]}'
            return (kind, rest)
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            return (kind, (fix(rest[0]), rest[1]))
        return node

    return {
        name: (consts, [(f, fix(node)) for f, node in fields])
        for name, (consts, fields) in typesdict.items()
    }


def action_types(name: str, text: str) -> dict:
    """Return the types rosidl derives from one .action, as rosbags type definitions.

    Goal, Result, Feedback, the SendGoal and GetResult services with their request, response and
    event messages, FeedbackMessage and the action itself.
    """
    pkg = name.split('/')[0]
    types: dict = {}
    for suffix, part in zip(('_Goal', '_Result', '_Feedback'), text.split('\n---\n')):
        types.update(_msg_namespace(get_types_from_msg(part, name + suffix), pkg))
    derived = {
        '_SendGoal_Request': f'unique_identifier_msgs/UUID goal_id\n{name}_Goal goal\n',
        '_SendGoal_Response': 'bool accepted\nbuiltin_interfaces/Time stamp\n',
        '_GetResult_Request': 'unique_identifier_msgs/UUID goal_id\n',
        '_GetResult_Response': f'int8 status\n{name}_Result result\n',
        '_FeedbackMessage': f'unique_identifier_msgs/UUID goal_id\n{name}_Feedback feedback\n',
    }
    for srv in ('_SendGoal', '_GetResult'):
        s = name + srv
        derived[srv + '_Event'] = (
            f'service_msgs/ServiceEventInfo info\n{s}_Request[<=1] request\n'
            f'{s}_Response[<=1] response\n'
        )
        derived[srv] = (
            f'{s}_Request request_message\n{s}_Response response_message\n{s}_Event event_message\n'
        )
    derived[''] = (
        f'{name}_Goal goal\n{name}_Result result\n{name}_Feedback feedback\n'
        f'{name}_SendGoal send_goal_service\n{name}_GetResult get_result_service\n'
        f'{name}_FeedbackMessage feedback_message\n'
    )
    for suffix, body in derived.items():
        types.update(get_types_from_msg(body, name + suffix))
    return types


def upstream_types() -> dict:
    types: dict = {}
    for name, text in UPSTREAM_MSGS.items():
        types.update(get_types_from_msg(text, name))
    for name, text in UPSTREAM_ACTIONS.items():
        types.update(action_types(name, text))
    return types


@pytest.fixture(scope='module')
def store():
    """Return rosbags' Jazzy store plus the upstream definitions above."""
    types = dict(get_typestore(Stores.ROS2_JAZZY).fielddefs)
    # rosbags keeps .msg `char` as char; rosidl maps it to uint8 (the upstream JSON, too).
    types.update(
        get_types_from_msg(
            """
uint8 REQUEST_SENT = 0
uint8 REQUEST_RECEIVED = 1
uint8 RESPONSE_SENT = 2
uint8 RESPONSE_RECEIVED = 3
uint8 event_type
builtin_interfaces/Time stamp
uint8[16] client_gid
int64 sequence_number
""",
            'service_msgs/msg/ServiceEventInfo',
        )
    )
    types.update(upstream_types())
    ts = get_typestore(Stores.EMPTY)
    ts.register(types)
    return ts


@pytest.fixture(scope='module')
def ours():
    """Every type our two packages define upstream (the expected set)."""
    return set(upstream_types())


def _prefix(pkg: str) -> Path:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(pkg))
    except PackageNotFoundError:
        pytest.fail(
            f'{pkg} is not installed: run scripts/setup.sh (pip set-up: interfaces_pip/) '
            f'or install ros-jazzy-{pkg.replace("_", "-")} (apt ROS), then source it'
        )


@pytest.fixture(scope='module')
def built():
    """{type: hash} from the installed type descriptions, and {type: {field: default}}."""
    hashes: dict[str, set[str]] = {}
    defaults: dict[str, dict[str, str]] = {}
    for pkg in PACKAGES:
        files = sorted((_prefix(pkg) / 'share' / pkg).glob('*/*.json'))
        assert files, f'no type descriptions under {_prefix(pkg)}/share/{pkg}'
        for path in files:
            data = json.loads(path.read_text())
            for entry in data['type_hashes']:
                hashes.setdefault(entry['type_name'], set()).add(entry['hash_string'])
            desc = data['type_description_msg']
            for td in [desc['type_description'], *desc['referenced_type_descriptions']]:
                defaults[td['type_name']] = {f['name']: f['default_value'] for f in td['fields']}
    return hashes, defaults


def test_independent_hashes_agree_with_upstream_literals(store):
    wrong = {
        k: (store.hash_rihs01(k), v)
        for k, v in UPSTREAM_LITERAL.items()
        if store.hash_rihs01(k) != v
    }
    assert not wrong, f'upstream definitions here vs published upstream hashes: {wrong}'


def test_built_type_descriptions_match_upstream(store, ours, built):
    hashes, _ = built
    mine = {t for t in hashes if t.split('/')[0] in PACKAGES}
    assert ours <= mine, f'upstream types not built: {sorted(ours - mine)}'
    if any('interfaces_pip' in str(_prefix(pkg)) for pkg in PACKAGES):
        # Our own build: every type it makes must be one this test knows upstream's hash of.
        assert mine == ours, f'types built but not checked here: {sorted(mine - ours)}'
    wrong = {}
    for name, got in sorted(hashes.items()):
        if name.split('/')[0] in PACKAGES and name not in ours:
            continue  # apt's full package has more types than we use
        want = store.hash_rihs01(name)
        if got != {want}:
            wrong[name] = (sorted(got), want)
    assert not wrong, 'built hash differs from upstream (built, upstream):\n' + '\n'.join(
        f'  {k}: {v[0]} != {v[1]}' for k, v in wrong.items()
    )
    for dep in (
        'geometry_msgs/msg/TransformStamped',
        'trajectory_msgs/msg/JointTrajectory',
        'std_msgs/msg/Header',
        'unique_identifier_msgs/msg/UUID',
        'service_msgs/msg/ServiceEventInfo',
        'builtin_interfaces/msg/Duration',
    ):
        assert dep in hashes, f'{dep} missing from the type descriptions'


class _TypeHash(ctypes.Structure):
    _fields_ = [('version', ctypes.c_uint8), ('value', ctypes.c_uint8 * 32)]


def test_type_support_hands_the_middleware_upstream_hashes(store, ours):
    wrong = {}
    for pkg in PACKAGES:
        lib = ctypes.CDLL(str(_prefix(pkg) / 'lib' / f'lib{pkg}__rosidl_generator_c.so'))
        for name in sorted(t for t in ours if t.startswith(pkg + '/')):
            fn = getattr(lib, name.replace('/', '__') + '__get_type_hash')
            fn.restype = ctypes.POINTER(_TypeHash)
            fn.argtypes = [ctypes.c_void_p]
            h = fn(None).contents
            got = f'RIHS{h.version:02d}_' + bytes(h.value).hex()
            if got != store.hash_rihs01(name):
                wrong[name] = got
    assert not wrong, f'type support hashes differ from upstream: {wrong}'


def _installed_definitions(pkg: str) -> dict:
    """Return the installed .msg / .action sources of `pkg`, parsed like the upstream ones."""
    types: dict = {}
    share = _prefix(pkg) / 'share' / pkg
    for path in sorted(share.glob('msg/*.msg')):
        name = f'{pkg}/msg/{path.stem}'
        if name in UPSTREAM_MSGS:
            types.update(get_types_from_msg(path.read_text(), name))
    for path in sorted(share.glob('action/*.action')):
        name = f'{pkg}/action/{path.stem}'
        if name in UPSTREAM_ACTIONS:
            types.update(action_types(name, path.read_text()))
    return types


def test_constants_and_defaults_match_upstream(built):
    import importlib

    upstream = upstream_types()
    installed: dict = {}
    for pkg in PACKAGES:
        installed.update(_installed_definitions(pkg))
    assert set(installed) == set(upstream)
    for name, (consts, _) in upstream.items():
        assert installed[name][0] == consts, f'{name}: constants differ from upstream'
        if not consts:
            continue
        pkg, kind, type_name = name.split('/')  # e.g. FollowJointTrajectory_Result
        cls = importlib.import_module(f'{pkg}.{kind}')
        for part in type_name.split('_'):  # -> FollowJointTrajectory.Result
            cls = getattr(cls, part)
        for const, _typ, value in consts:
            assert getattr(cls, const) == value, f'{name}.{const} in Python'
    _, defaults = built
    got = {
        (t, f): d
        for t, fields in defaults.items()
        if t.split('/')[0] in PACKAGES
        for f, d in fields.items()
        if d and t in upstream
    }
    assert got == UPSTREAM_DEFAULTS


def test_cdr_from_rclpy_reads_back_with_the_upstream_definitions(store):
    """The generated C type support lays out bytes exactly as upstream's definitions say."""
    from control_msgs.action import FollowJointTrajectory, GripperCommand
    from control_msgs.msg import JointComponentTolerance, JointTolerance
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import serialize_message
    from tf2_msgs.msg import TFMessage

    tf = TransformStamped()
    tf.header.frame_id, tf.child_frame_id = 'link_base', 'camera_color_optical_frame'
    tf.transform.translation.x, tf.transform.rotation.w = 0.25, 1.0
    back = store.deserialize_cdr(
        serialize_message(TFMessage(transforms=[tf, tf])), 'tf2_msgs/msg/TFMessage'
    )
    assert [t.child_frame_id for t in back.transforms] == ['camera_color_optical_frame'] * 2
    assert back.transforms[1].transform.translation.x == 0.25

    result = GripperCommand.Result(position=0.42, effort=3.5, stalled=False, reached_goal=True)
    back = store.deserialize_cdr(
        serialize_message(result), 'control_msgs/action/GripperCommand_Result'
    )
    assert (back.position, back.effort, back.stalled, back.reached_goal) == (0.42, 3.5, False, True)
    goal = FollowJointTrajectory.Goal()
    goal.trajectory.joint_names = ['joint1', 'joint2']
    goal.path_tolerance = [JointTolerance(name='joint1', position=0.01)]
    goal.component_goal_tolerance = [
        JointComponentTolerance(
            joint_name='j', component=JointComponentTolerance.ROTATION, velocity=0.5
        )
    ]
    goal.goal_time_tolerance.sec = 2
    back = store.deserialize_cdr(
        serialize_message(goal), 'control_msgs/action/FollowJointTrajectory_Goal'
    )
    assert back.trajectory.joint_names == ['joint1', 'joint2']
    assert back.path_tolerance[0].name == 'joint1' and back.path_tolerance[0].position == 0.01
    assert back.component_goal_tolerance[0].component == 5
    assert back.goal_time_tolerance.sec == 2


def test_gripper_action_round_trip(probe):
    """An rclpy GripperCommand server and client (the xArm driver's gripper action) work.

    On the test's probe node: goal, feedback and result all arrive.
    """
    from control_msgs.action import GripperCommand
    from control_msgs.msg import GripperCommand as Command
    from rclpy.action import ActionClient, ActionServer

    def execute(handle):
        cmd = handle.request.command
        handle.publish_feedback(GripperCommand.Feedback(position=cmd.position / 2, effort=1.0))
        time.sleep(0.2)  # let the feedback reach the client before the result
        handle.succeed()
        return GripperCommand.Result(
            position=cmd.position, effort=cmd.max_effort, stalled=False, reached_goal=True
        )

    server = ActionServer(probe, GripperCommand, 'test_gripper/gripper_action', execute)
    client = ActionClient(probe, GripperCommand, 'test_gripper/gripper_action')
    try:
        assert client.wait_for_server(timeout_sec=10.0), 'action server not discovered'
        feedback = []
        sent = client.send_goal_async(
            GripperCommand.Goal(command=Command(position=0.85, max_effort=10.0)),
            feedback_callback=lambda msg: feedback.append(msg.feedback),
        )
        deadline = time.monotonic() + 10.0
        while not sent.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        handle = sent.result()
        assert handle is not None and handle.accepted
        got = handle.get_result_async()
        while not got.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got.done(), 'no result within 10 s'
        result = got.result().result
        assert (result.position, result.effort, result.reached_goal) == (0.85, 10.0, True)
        assert [f.position for f in feedback] == [0.425]
    finally:
        server.destroy()
        client.destroy()
