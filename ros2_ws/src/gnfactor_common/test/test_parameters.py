"""The parameter table: declared with descriptions and read_only, compared with YAML files."""

import pytest
import rclpy

from gnfactor_common.parameters import Param, declare_parameters, undeclared, yaml_keys

TABLE = {'rate': (10.0, 'how often, Hz'), 'topic': Param('/x', 'input topic', read_only=False)}


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    n = rclpy.create_node(
        'table_test',
        context=context,
        parameter_overrides=[rclpy.parameter.Parameter('rate', value=25.0)],
    )
    yield n
    n.destroy_node()
    rclpy.shutdown(context=context)


def test_the_table_is_declared_with_descriptions_and_read_only(node):
    assert declare_parameters(node, TABLE) == {'rate': 25.0, 'topic': '/x'}
    rate, topic = node.describe_parameters(['rate', 'topic'])
    assert (rate.description, rate.read_only) == ('how often, Hz', True)
    assert (topic.description, topic.read_only) == ('input topic', False)
    # A read-only parameter refuses a change at run time; the other takes it.
    assert not node.set_parameters([rclpy.parameter.Parameter('rate', value=1.0)])[0].successful
    assert node.set_parameters([rclpy.parameter.Parameter('topic', value='/y')])[0].successful


def test_yaml_keys_not_in_the_table_are_found(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(
        '/**:\n  ros__parameters:\n    rate: 5.0\n    use_sim_time: true\n'
        'other_node:\n  ros__parameters:\n    x: 1\n'
        'table_test:\n  ros__parameters:\n    rat: 3.0\n'
    )
    assert yaml_keys(f, 'table_test') == {'rate', 'use_sim_time', 'rat'}
    assert undeclared([f], 'table_test', TABLE) == {'rat'}  # the typo; x is another node's


def test_check_ranges_names_the_first_parameter_out_of_range():
    from gnfactor_common.parameters import check_ranges

    values = {'rate': -1.0, 'depth': 0}
    check_ranges(values, (('rate', True), ('depth', True)))
    with pytest.raises(ValueError, match=r'parameter rate = -1.0 is out of range'):
        check_ranges(values, (('rate', values['rate'] > 0), ('depth', values['depth'] >= 1)))
