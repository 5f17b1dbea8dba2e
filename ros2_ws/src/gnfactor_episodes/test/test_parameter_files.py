"""config/record.yaml sets exactly the parameters `record` declares (rclpy ignores unknown keys)."""

from pathlib import Path

from gnfactor_common.parameters import differing_defaults, yaml_keys
from gnfactor_episodes.record_node import RECORD_PARAMETERS

RECORD_YAML = Path(__file__).resolve().parents[1] / 'config' / 'record.yaml'


def test_record_yaml_is_the_table():
    assert yaml_keys(RECORD_YAML, 'record') == set(RECORD_PARAMETERS)


def test_the_file_repeats_the_tables_defaults():
    assert differing_defaults(RECORD_YAML, 'record', RECORD_PARAMETERS) == {}
