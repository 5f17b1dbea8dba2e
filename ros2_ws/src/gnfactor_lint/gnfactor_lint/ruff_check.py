"""The workspace's lint and format check: ruff on a package's Python files (no ROS).

`check_package(package_dir)` runs `ruff check` (pycodestyle, pyflakes, pydocstyle with
ament_pep257's convention, flake8-quotes, isort) and `ruff format --check` on the package and
returns their findings as text ('' = clean). Each package's test/test_lint.py asserts that it is
empty (they test_depend on gnfactor_lint, as packages test_depend on ament_flake8 and
ament_pep257); tests/test_lint.py does the same for tests/ and benchmarks/.

The settings are one file, gnfactor_lint's ruff.toml (its comment says why ruff). `config_for`
finds it: the nearest ruff.toml walking up from the package (in the repository: the root
ruff.toml, which `extend`s gnfactor_lint's), else the copy gnfactor_lint installs as
share/gnfactor_lint/ruff.toml (a package built without the repository).

ruff is a pip package in both set-ups: requirements.txt pins it (scripts/setup.sh and the Docker
image install it); with apt-installed ROS 2, install it with pip as well
(`pip install ruff==<the version requirements.txt pins>`: the apt archives and rosdep have no
such ruff). The settings' `required-version` refuses any other version, and RuffNotFound says
what to do when there is no ruff at all.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Sequence

CONFIG_NAME = 'ruff.toml'
PACKAGE = 'gnfactor_lint'


class RuffNotFound(RuntimeError):
    """No ruff executable or module: the check cannot run (it is not skipped)."""


def ruff_command() -> list[str]:
    """Return the command that runs ruff: the `ruff` on PATH, else `python -m ruff`."""
    exe = shutil.which('ruff')
    if exe:
        return [exe]
    if importlib.util.find_spec('ruff') is not None:
        return [sys.executable, '-m', 'ruff']
    raise RuffNotFound(
        'ruff is not installed: `pip install -r requirements.txt` (pip set-up: scripts/setup.sh), '
        'or with apt-installed ROS 2 `pip install ruff==<the version requirements.txt pins>`'
    )


def installed_config() -> Path | None:
    """Return share/gnfactor_lint/ruff.toml of the sourced workspace, None if not installed."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return None
    try:
        path = Path(get_package_share_directory(PACKAGE)) / CONFIG_NAME
    except PackageNotFoundError:
        return None
    return path if path.is_file() else None


def config_for(path: str | Path) -> Path:
    """Return the ruff.toml for `path`: the nearest one above it, else gnfactor_lint's installed.

    FileNotFoundError when there is neither (gnfactor_lint not built, or its workspace not
    sourced).
    """
    start = Path(path).resolve()
    for folder in (start, *start.parents):
        candidate = folder / CONFIG_NAME
        if candidate.is_file():
            return candidate
    installed = installed_config()
    if installed is None:
        raise FileNotFoundError(
            f'no {CONFIG_NAME} above {start} and no share/{PACKAGE}/{CONFIG_NAME} installed '
            f'(build {PACKAGE} and source the workspace)'
        )
    return installed


def check(paths: Sequence[str | Path], config: str | Path, cwd: str | Path | None = None) -> str:
    """Run `ruff check` and `ruff format --check` on `paths` with `config`; return the findings.

    '' when both pass. Paths in the text are relative to `cwd` (default: the current directory).
    No cache is written (the check runs in source trees).
    """
    ruff = ruff_command()
    targets = [str(Path(p)) for p in paths]
    common = ['--config', str(config), '--no-cache']
    runs = [
        ('ruff check', [*ruff, 'check', *common, '--output-format', 'concise', *targets]),
        ('ruff format --check', [*ruff, 'format', '--check', *common, *targets]),
    ]
    findings = []
    for what, command in runs:
        result = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=300)
        if result.returncode != 0:
            text = '\n'.join(s.strip() for s in (result.stdout, result.stderr) if s.strip())
            findings.append(f'{what} (exit {result.returncode}):\n{text}')
    return '\n\n'.join(findings)


def check_package(package_dir: str | Path) -> str:
    """Return the ruff findings of the package in `package_dir` ('' = clean), paths relative."""
    package_dir = Path(package_dir).resolve()
    return check([package_dir], config_for(package_dir), cwd=package_dir)
