"""config/*.yaml set exactly the parameters the nodes declare (rclpy ignores unknown keys)."""

from pathlib import Path

import yaml

from gnfactor_common.parameters import as_param, undeclared, yaml_keys
from xarm_motion.ros_common import ROBOT_PARAMETERS
from xarm_motion.servo_node import SERVO_PARAMETERS
from xarm_motion.trajectory_node import TRAJECTORY_PARAMETERS

CONFIG = Path(__file__).resolve().parents[1] / 'config'
NODES = {  # node name -> (its parameter files in the order the graphs pass them, its table)
    'trajectory': ([CONFIG / 'trajectory.yaml'], {**ROBOT_PARAMETERS, **TRAJECTORY_PARAMETERS}),
    'servo': (
        [CONFIG / 'trajectory.yaml', CONFIG / 'servo.yaml'],
        {**ROBOT_PARAMETERS, **SERVO_PARAMETERS},
    ),
}


def test_every_key_is_declared_and_every_parameter_is_in_the_files():
    # servo reads trajectory.yaml for the robot section and ignores trajectory's own keys.
    ignored = {'servo': set(TRAJECTORY_PARAMETERS) - set(SERVO_PARAMETERS)}
    for node, (files, table) in NODES.items():
        assert not undeclared(files, node, table) - ignored.get(node, set()), node
        given = set().union(*(yaml_keys(f, node) for f in files)) - ignored.get(node, set())
        assert given == set(table), f'{node}: not in its files: {set(table) - given}'


def test_the_files_repeat_the_tables_defaults():
    """The tables' defaults and the shipped files agree.

    So a node run without the file (or under another name) behaves as documented.
    """
    for node, (files, table) in NODES.items():
        values = {}
        for f in files:
            doc = yaml.safe_load(f.read_text())
            for section in ('/**', node):
                values.update((doc.get(section) or {}).get('ros__parameters', {}))
        for name, value in values.items():
            if name not in table:  # servo: trajectory's own keys
                continue
            default = as_param(table[name]).default
            assert value == default or (
                isinstance(default, (list, tuple)) and list(value) == list(default)
            ), (node, name, value, default)
