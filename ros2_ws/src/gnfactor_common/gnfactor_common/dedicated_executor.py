"""A node spun by an executor and thread of its own, for callbacks that must never wait.

The estop in `trajectory` and the arm controller's command topic in `sim` live on one each:
whatever the main node's executor is busy with (planning, a burst of joint states, gripper
goals, a physics thread holding the GIL), their callbacks run as soon as a message arrives.
"""

from __future__ import annotations

import threading

from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


class DedicatedExecutorNode:
    """`node`: a Node named `name` in `context`, spun in its own thread until `stop()`."""

    def __init__(self, name: str, context: Context, thread_name: str | None = None) -> None:
        # No parameter services or /rosout of its own: fewer endpoints for DDS discovery to
        # match at start-up (its callbacks log through the main node's logger).
        self.node = Node(name, context=context, start_parameter_services=False, enable_rosout=False)
        self._context = context
        self._stop = threading.Event()
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=thread_name or name, daemon=True)

    def start(self) -> DedicatedExecutorNode:
        """Start spinning (after the node's subscriptions are made); return self."""
        self._thread.start()
        return self

    def _spin(self) -> None:
        try:
            while self._context.ok() and not self._stop.is_set():
                self._executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass  # rclpy shut down (Ctrl-C) before stop() ended this thread

    def stop(self) -> None:
        """Stop the thread, then destroy the node (call before the main node is destroyed)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self.node.destroy_node()
