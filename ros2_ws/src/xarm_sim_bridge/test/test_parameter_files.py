"""config/*.yaml set exactly the parameters the nodes declare (rclpy ignores unknown keys).

sim.yaml all of `sim`'s, sim_128x128.yaml (an overlay) only declared ones.
"""

from pathlib import Path

from gnfactor_common.parameters import differing_defaults, undeclared, yaml_keys
from xarm_sim_bridge.sim_node import SIM_PARAMETERS

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def test_sim_yaml_is_the_table_and_the_overlay_only_declared_keys():
    assert yaml_keys(CONFIG / 'sim.yaml', 'sim') == set(SIM_PARAMETERS)
    assert not undeclared([CONFIG / 'sim_128x128.yaml'], 'sim', SIM_PARAMETERS)
    assert yaml_keys(CONFIG / 'sim_128x128.yaml', 'sim') == {
        'image_width',
        'image_height',
        'focal_length',
    }


def test_the_file_repeats_the_tables_defaults():
    assert differing_defaults(CONFIG / 'sim.yaml', 'sim', SIM_PARAMETERS) == {}
