"""Small helpers shared by the system tests (import as `from support import wait_for`)."""

from __future__ import annotations

import time
from typing import Callable

import pytest


def wait_for(
    predicate: Callable[[], bool], timeout: float, what: str, period: float = 0.02
) -> None:
    """Poll `predicate` until true or fail the test after `timeout` seconds naming `what`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(period)
    pytest.fail(f'timed out after {timeout:.1f} s waiting for {what}')


def read_log(tmp_path, name: str) -> str:
    """Return the output of node process `name` in this test so far."""
    path = tmp_path / 'logs' / f'{name}.log'
    return path.read_text(errors='replace') if path.exists() else ''
