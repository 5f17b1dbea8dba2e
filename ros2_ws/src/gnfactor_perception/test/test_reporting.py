"""The voxelizer's diagnostics counters."""

from gnfactor_perception.reporting import OK, WARN, VoxelizerStats


def test_stats_report_levels_and_values():
    s = VoxelizerStats()
    level, message, _ = s.report({})
    assert (level, message) == (OK, 'waiting for camera frames')
    s.received('/cam/color')
    level, message, _ = s.report({})
    assert level == WARN and 'no cloud' in message
    s.received('/cam/color')
    s.published(0.004, 120)
    s.drop('unpaired_depth', 2)
    level, message, values = s.report({'grid_size': '100'})
    values = dict(values)
    assert level == OK and message.startswith('1 clouds, 4.0 ms')
    assert values['frames_in /cam/color'] == '2' and values['frames_out'] == '1'
    assert values['dropped unpaired_depth'] == '2' and values['dropped total'] == '2'
    assert values['processing_ms last period mean'] == '4.000'
    assert values['occupied_cells last'] == '120' and values['grid_size'] == '100'
    s.drop('bad_color', error='/cam/color: unsupported colour encoding')
    level, message, values = s.report({})
    assert level == WARN and 'unsupported colour encoding' in message
    assert dict(values)['processing_ms last period mean'] == 'n/a'
    assert dict(values)['processing_ms max'] == '4.000'
    assert s.report({})[0] == OK  # a new period, nothing bad in it
