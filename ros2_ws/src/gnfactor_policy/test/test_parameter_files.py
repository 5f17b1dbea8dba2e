"""config/act.yaml sets exactly the parameters `act` declares (rclpy ignores unknown keys)."""
from pathlib import Path

from gnfactor_common.parameters import yaml_keys
from gnfactor_policy.act_node import PARAMETERS

ACT_YAML = Path(__file__).resolve().parents[1] / 'config' / 'act.yaml'


def test_act_yaml_is_the_table():
    assert yaml_keys(ACT_YAML, 'act') == set(PARAMETERS)
