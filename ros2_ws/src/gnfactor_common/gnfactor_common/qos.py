"""The QoS profiles of docs/interfaces.md (one place, so publishers and subscribers match)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Latched: the last message reaches late joiners (instruction, estop, metadata, /tf_static,
#: /robot_description): reliable, transient local, depth 1.
LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)


def reliable(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep the last `depth`."""
    return QoSProfile(
        depth=depth, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
    )


def best_effort(depth: int = 10) -> QoSProfile:
    """Best effort, volatile, keep the last `depth` (matches reliable publishers too)."""
    return QoSProfile(
        depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST
    )


def event_history(depth: int = 50) -> QoSProfile:
    """Return reliable, transient local, keep the last `depth`, for an event stream.

    A reader that the writer matches after the first events went out (discovery is not
    symmetric) still gets them: act's episode events.
    """
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
        history=HistoryPolicy.KEEP_LAST,
    )
