"""config/gnfactor.rviz shows what the graph publishes; the launch files start nodes that exist.

No RViz and no `launch` in the pip set-up: the .rviz file is read as the YAML RViz reads, and
the launch files are parsed (ast): each is one `generate('<graph>')` call (test_launch_files.py
expands them with the real launch API where it is installed).
"""

import ast
from pathlib import Path

import pytest
import yaml

from gnfactor_bringup.process_graph import executable_path

PACKAGE = Path(__file__).resolve().parents[1]
RVIZ = PACKAGE / 'config' / 'gnfactor.rviz'


def displays() -> dict:
    config = yaml.safe_load(RVIZ.read_text())
    return {d['Name']: d for d in config['Visualization Manager']['Displays']}


def test_rviz_fixed_frame_is_link_base():
    config = yaml.safe_load(RVIZ.read_text())
    assert config['Visualization Manager']['Global Options']['Fixed Frame'] == 'link_base'


@pytest.mark.parametrize(
    'name, plugin, topic',
    [
        ('Camera', 'Image', '/camera/camera/color/image_raw'),
        ('Voxels', 'PointCloud2', '/gnfactor/voxels'),
        ('Policy markers', 'MarkerArray', '/gnfactor/policy/markers'),
        ('Planned path', 'MarkerArray', '/gnfactor/motion/planned_path'),
    ],
)
def test_rviz_shows_each_topic(name, plugin, topic):
    display = displays()[name]
    assert display['Class'] == f'rviz_default_plugins/{plugin}'
    assert display['Topic']['Value'] == topic
    assert display['Enabled'] is True


def test_rviz_robot_model_reads_the_latched_description_and_tf_is_shown():
    shown = displays()
    model = shown['RobotModel']
    assert model['Class'] == 'rviz_default_plugins/RobotModel'
    assert model['Description Source'] == 'Topic'
    # state_publisher latches /robot_description: a volatile subscription would never get it.
    assert model['Description Topic']['Value'] == '/robot_description'
    assert model['Description Topic']['Durability Policy'] == 'Transient Local'
    assert shown['TF']['Class'] == 'rviz_default_plugins/TF'


def test_rviz_voxels_are_coloured_from_the_rgb_field():
    voxels = displays()['Voxels']
    assert voxels['Color Transformer'] == 'RGB8'  # the cloud's packed `rgb` float field


def test_the_rviz_file_is_installed():
    installed = (
        Path(executable_path('gnfactor_bringup', 'demo')).parents[2]
        / 'share'
        / 'gnfactor_bringup'
        / 'config'
        / 'gnfactor.rviz'
    )
    assert installed.read_text() == RVIZ.read_text(), 'rebuild: the installed .rviz is stale'


def launch_graph(path: Path) -> str | None:
    """Return the graph name of a launch file's `generate('<name>')` call (None: it has none)."""
    for call in ast.walk(ast.parse(path.read_text())):
        if (
            isinstance(call, ast.Call)
            and getattr(call.func, 'id', None) == 'generate'
            and call.args
            and isinstance(call.args[0], ast.Constant)
        ):
            return call.args[0].value
    return None


@pytest.mark.parametrize(
    'launch_file', sorted((PACKAGE / 'launch').glob('*.launch.py')), ids=lambda p: p.name
)
def test_each_launch_file_is_its_graph_from_the_one_description(launch_file):
    """A launch file holds no nodes of its own: it is `generate('<its name>')`.

    So it cannot drift from the pip starter and evaluate (test_graph.py checks the graphs
    themselves).
    """
    from gnfactor_bringup.graph import GRAPHS

    name = launch_file.name.removesuffix('.launch.py')
    assert launch_graph(launch_file) == name and name in GRAPHS
    assert 'launch_ros.actions' not in launch_file.read_text()


def test_every_graph_has_a_launch_file():
    from gnfactor_bringup.graph import GRAPHS

    assert {
        p.name.removesuffix('.launch.py') for p in (PACKAGE / 'launch').glob('*.launch.py')
    } == set(GRAPHS)
