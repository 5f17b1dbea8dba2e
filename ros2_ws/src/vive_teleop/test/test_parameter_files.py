"""config/teleop.yaml (one /** file for `vive` and `teleop`) sets exactly what the two declare.

Every key belongs to one of them, and each node finds all of its own there.
"""

from pathlib import Path

from gnfactor_common.parameters import differing_defaults, yaml_keys
from vive_teleop.teleop_node import TELEOP_PARAMETERS
from vive_teleop.vive_node import VIVE_PARAMETERS

TELEOP_YAML = Path(__file__).resolve().parents[1] / 'config' / 'teleop.yaml'


def test_teleop_yaml_is_the_two_tables():
    assert yaml_keys(TELEOP_YAML, 'teleop') == set(TELEOP_PARAMETERS) | set(VIVE_PARAMETERS)


def test_the_file_repeats_the_tables_defaults():
    assert differing_defaults(TELEOP_YAML, 'teleop', TELEOP_PARAMETERS) == {}
    assert differing_defaults(TELEOP_YAML, 'vive', VIVE_PARAMETERS) == {}
