"""config/voxelizer.yaml sets exactly the parameters `voxelizer` declares, but one.

rclpy ignores unknown keys. The one left out is calibration_files, which has no default on
purpose (per deployment).
"""

from pathlib import Path

from gnfactor_common.parameters import differing_defaults, undeclared, yaml_keys
from gnfactor_perception.voxelizer_node import PARAMETERS

VOXELIZER_YAML = Path(__file__).resolve().parents[1] / 'config' / 'voxelizer.yaml'


def test_voxelizer_yaml_matches_the_table():
    assert not undeclared([VOXELIZER_YAML], 'voxelizer', PARAMETERS)
    assert set(PARAMETERS) - yaml_keys(VOXELIZER_YAML, 'voxelizer') == {'calibration_files'}


def test_the_file_repeats_the_tables_defaults():
    assert differing_defaults(VOXELIZER_YAML, 'voxelizer', PARAMETERS) == {}
