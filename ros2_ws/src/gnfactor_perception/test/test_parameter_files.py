"""config/voxelizer.yaml sets exactly the parameters `voxelizer` declares (rclpy ignores
unknown keys), except calibration_files, which has no default on purpose (per deployment)."""
from pathlib import Path

from gnfactor_common.parameters import undeclared, yaml_keys
from gnfactor_perception.voxelizer_node import PARAMETERS

VOXELIZER_YAML = Path(__file__).resolve().parents[1] / 'config' / 'voxelizer.yaml'


def test_voxelizer_yaml_matches_the_table():
    assert not undeclared([VOXELIZER_YAML], 'voxelizer', PARAMETERS)
    assert set(PARAMETERS) - yaml_keys(VOXELIZER_YAML, 'voxelizer') == {'calibration_files'}
