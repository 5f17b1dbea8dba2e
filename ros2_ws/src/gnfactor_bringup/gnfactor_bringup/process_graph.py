"""Start ROS 2 nodes as separate processes, the way `ros2 run` does, and stop them cleanly.

No rclpy here: this module only finds installed executables and manages processes, so the
same code serves the bringup commands, the tests and machines without the `ros2` CLI.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

#: How long a node with `after_file` waits for that file before the graph gives up, s.
AFTER_FILE_TIMEOUT = 120.0


def _load_libc():
    try:
        return (
            ctypes.CDLL('libc.so.6', use_errno=True) if sys.platform.startswith('linux') else None
        )
    except OSError:
        return None


# Loaded here, not in die_with_parent: that also runs between fork and exec (preexec_fn),
# where an import could deadlock on a lock another thread held at the fork.
_LIBC = _load_libc()


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Have the kernel send `sig` to this process when its parent dies.

    Linux prctl PR_SET_PDEATHSIG; a no-op elsewhere. Node processes run in their own session, so
    without this a killed parent (a test's timeout, a crashed evaluate) leaves its graph running.
    """
    if _LIBC is not None:
        _LIBC.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG


def executable_path(package: str, executable: str) -> Path:
    """Return the installed path of `executable` of `package` (what `ros2 run` runs).

    Looks the package prefix up in the ament index of the sourced workspace
    (AMENT_PREFIX_PATH), then `<prefix>/lib/<package>/<executable>`.
    """
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / 'lib' / package / executable
    if not path.is_file():
        raise FileNotFoundError(f'{package} has no executable {executable!r} (looked at {path})')
    return path


def share_path(package: str, *parts: str) -> Path:
    """Return a path under the installed share directory of `package`."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package), *parts)


def wait_for_file(
    path: str | os.PathLike,
    timeout: float,
    give_up: Callable[[], bool] = lambda: False,
    poll: float = 0.05,
) -> bool:
    """Wait until `path` exists (True), `timeout` seconds pass or `give_up()` is true (False)."""
    deadline = time.monotonic() + timeout
    while not Path(path).exists():
        if give_up() or time.monotonic() > deadline:
            return False
        time.sleep(poll)
    return True


@dataclass
class NodeProcess:
    """One node to run: package, executable, parameter files and single parameter overrides."""

    package: str
    executable: str
    params_files: Sequence[str | os.PathLike] = ()
    parameters: Mapping[str, object] = field(default_factory=dict)
    arguments: Sequence[str] = ()
    name: str | None = None
    # Start only once this file exists (e.g. the camera calibration the sim writes at start-up).
    after_file: str | os.PathLike | None = None

    def command(self) -> list[str]:
        """Return the argv that runs this node, `ros2 run` style."""
        cmd = [str(executable_path(self.package, self.executable)), *self.arguments]
        ros_args: list[str] = []
        for f in self.params_files:
            ros_args += ['--params-file', str(f)]
        for key, value in self.parameters.items():
            ros_args += ['-p', f'{key}:={_param_literal(value)}']
        if self.name:
            ros_args += ['-r', f'__node:={self.name}']
        return cmd + (['--ros-args', *ros_args] if ros_args else [])


def _param_literal(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_literal(v) for v in value) + ']'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


class ProcessGraph:
    """A set of node processes started together and always shut down together.

    Use as a context manager. SIGINT first (rclpy's clean shutdown), then SIGTERM, then SIGKILL.
    """

    def __init__(
        self,
        nodes: Sequence[NodeProcess],
        env: Mapping[str, str] | None = None,
        log_dir: str | os.PathLike | None = None,
    ) -> None:
        self.nodes = list(nodes)
        self.env = dict(os.environ if env is None else env)
        self.log_dir = Path(log_dir) if log_dir else None
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs: list = []

    def start(self) -> 'ProcessGraph':
        """Start every node; each gets its own process group so Ctrl-C handling stays ours."""
        for node in self.nodes:
            key = node.name or node.executable
            if node.after_file is not None:
                self._wait_for_file(Path(node.after_file), key)
            out = None
            if self.log_dir:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                out = open(self.log_dir / f'{key}.log', 'wb')
                self._logs.append(out)
            self.processes[key] = subprocess.Popen(
                node.command(),
                env=self.env,
                stdout=out,
                stderr=subprocess.STDOUT if out else None,
                start_new_session=True,
                preexec_fn=die_with_parent,
            )
        return self

    def _wait_for_file(self, path: Path, key: str, timeout: float = AFTER_FILE_TIMEOUT) -> None:
        if not wait_for_file(path, timeout, lambda: bool(self.failed())):
            self.stop()
            raise RuntimeError(
                f'{key} waits for {path}, which did not appear (exited nodes: {self.failed()})'
            )

    def failed(self) -> dict[str, int]:
        """Nodes that have exited already, with their return codes."""
        return {k: p.returncode for k, p in self.processes.items() if p.poll() is not None}

    def stop(self, timeout: float = 5.0) -> dict[str, int]:
        """Stop all nodes (SIGINT, then SIGTERM, then SIGKILL) and return their exit codes."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.processes.values() if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)
        for f in self._logs:
            f.close()
        return {k: p.wait() for k, p in self.processes.items()}

    def __enter__(self) -> 'ProcessGraph':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv: Sequence[str] | None = None) -> int:
    """Wait for a file: `python -m gnfactor_bringup.process_graph wait PATH [TIMEOUT]`.

    Exit 0 once PATH exists, 1 after TIMEOUT s (the launch files start an `after_file` node when
    this exits 0).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) not in (2, 3) or args[0] != 'wait':
        print(
            'usage: python -m gnfactor_bringup.process_graph wait PATH [TIMEOUT_S]', file=sys.stderr
        )
        return 2
    timeout = float(args[2]) if len(args) == 3 else AFTER_FILE_TIMEOUT
    if wait_for_file(args[1], timeout):
        return 0
    print(f'{args[1]} did not appear within {timeout:g} s', file=sys.stderr)
    return 1


def which_ros2() -> str | None:
    """Return the `ros2` CLI if this machine has one (apt installs), else None (pip wheels)."""
    return shutil.which('ros2')


if __name__ == '__main__':
    sys.exit(main())
