"""config/act.yaml sets exactly the parameters `act` declares (rclpy ignores unknown keys)."""

from pathlib import Path

from gnfactor_common.contract import KEYFRAME_BUDGET
from gnfactor_common.parameters import as_param, differing_defaults, yaml_keys
from gnfactor_policy.act_node import PARAMETERS

ACT_YAML = Path(__file__).resolve().parents[1] / 'config' / 'act.yaml'


def test_act_yaml_is_the_table():
    assert yaml_keys(ACT_YAML, 'act') == set(PARAMETERS)


def test_act_yaml_repeats_the_defaults_and_the_one_keyframe_budget():
    assert differing_defaults(ACT_YAML, 'act', PARAMETERS) == {}
    assert as_param(PARAMETERS['keyframe_budget']).default == KEYFRAME_BUDGET


def test_only_the_keyframe_budget_may_change_at_run_time():
    assert [n for n, e in PARAMETERS.items() if not as_param(e).read_only] == ['keyframe_budget']
