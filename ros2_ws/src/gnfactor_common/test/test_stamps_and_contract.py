"""Stamp conversions, and the contract constants docs/interfaces.md names."""

from pathlib import Path

from builtin_interfaces.msg import Time

from gnfactor_common import contract
from gnfactor_common.stamps import stamp_ns, stamp_seconds, time_msg


def test_stamps_round_trip_without_losing_a_second():
    assert stamp_ns(Time(sec=3, nanosec=5)) == 3_000_000_005
    assert stamp_seconds(Time()) is None
    assert stamp_seconds(Time(sec=1, nanosec=500_000_000)) == 1.5
    t = time_msg(2.9999999999)  # rounding the fraction alone gave 2.0: a stamp back in time
    assert (t.sec, t.nanosec) == (3, 0)
    assert stamp_ns(time_msg(12.345678901)) == 12_345_678_901


def test_every_topic_of_the_contract_is_in_docs_interfaces():
    docs = Path(__file__).resolve().parents[4] / 'docs' / 'interfaces.md'
    if not docs.is_file():  # an installed package without the repository around it
        return
    text = docs.read_text()
    topics = {
        k: v
        for k, v in vars(contract).items()
        if k.isupper() and isinstance(v, str) and v.startswith('/')
    }
    missing = {k: v for k, v in topics.items() if v not in text}
    assert not missing, f'constants naming topics docs/interfaces.md does not list: {missing}'
    assert (
        contract.GRIPPER_CLOSED == 0.85
        and contract.GRIPPER_JOINT in contract.XARM_GRIPPER_STATE_JOINTS
    )


def test_pose_matrix_is_the_homogeneous_transform():
    import numpy as np
    from scipy.spatial.transform import Rotation

    from gnfactor_common.geometry import pose_matrix

    q = Rotation.from_euler('xyz', [10, -20, 30], degrees=True).as_quat()
    T = pose_matrix([0.1, -0.2, 0.3], 2.0 * q)  # scipy normalises
    np.testing.assert_allclose(T[:3, :3], Rotation.from_quat(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.1, -0.2, 0.3])
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
