"""gnfactor_lint.ruff_check on small packages made here, and its one configuration."""

import re
import subprocess
from pathlib import Path

import pytest

from gnfactor_lint import ruff_check
from gnfactor_lint.ruff_check import RuffNotFound, check_package, config_for, ruff_command

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SETTINGS = PACKAGE_ROOT / 'ruff.toml'


def make_package(tmp_path: Path, source: str) -> Path:
    """Write a package `demo_pkg` with one module, under a ruff.toml that extends the settings."""
    (tmp_path / 'ruff.toml').write_text(f'extend = "{SETTINGS}"\n')
    package = tmp_path / 'demo_pkg'
    (package / 'demo_pkg').mkdir(parents=True)
    (package / 'demo_pkg' / '__init__.py').write_text('')
    (package / 'demo_pkg' / 'node.py').write_text(source)
    return package


def test_a_clean_package_has_no_findings(tmp_path):
    source = '"""A module."""\n\n\ndef half(x):\n    """Return half of x."""\n    return x / 2\n'
    package = make_package(tmp_path, source)
    assert check_package(package) == ''


def test_findings_name_the_file_the_rule_and_the_formatting(tmp_path):
    package = make_package(
        tmp_path,
        'import os\n\n\ndef half(x):\n    """Returns half of x."""\n    return x / 2\n'
        '\n\nNAME = "double"\n',
    )
    findings = check_package(package)
    assert 'demo_pkg/node.py' in findings
    assert 'F401' in findings  # unused import
    assert 'D401' in findings  # not imperative
    assert 'Q000' in findings  # double quotes
    assert 'ruff format --check' in findings and '1 file would be reformatted' in findings


def test_the_nearest_config_above_the_package_is_used(tmp_path):
    package = make_package(tmp_path, '')
    assert config_for(package) == tmp_path / 'ruff.toml'
    # In the repository, a package's config is the root ruff.toml (or gnfactor_lint's own).
    assert config_for(PACKAGE_ROOT) == SETTINGS


def test_the_installed_config_is_the_settings_file():
    installed = ruff_check.installed_config()
    if installed is None:
        pytest.skip('gnfactor_lint is not installed in a sourced workspace')
    assert installed.read_text() == SETTINGS.read_text()


def test_the_repository_root_config_only_extends_gnfactor_lints():
    root = PACKAGE_ROOT.parents[2] / 'ruff.toml'
    if not root.is_file():
        pytest.skip('not in the repository')
    settings = [
        line for line in root.read_text().splitlines() if line.strip() and not line.startswith('#')
    ]
    assert settings == ['extend = "ros2_ws/src/gnfactor_lint/ruff.toml"']


def test_required_version_is_the_pinned_one():
    requirements = PACKAGE_ROOT.parents[2] / 'requirements.txt'
    if not requirements.is_file():
        pytest.skip('not in the repository')
    pin = re.search(r'^ruff==(\S+)', requirements.read_text(), re.M)
    required = re.search(r'^required-version = "==(\S+)"', SETTINGS.read_text(), re.M)
    assert pin and required and pin[1] == required[1]
    version = subprocess.run([*ruff_command(), '--version'], capture_output=True, text=True)
    assert version.stdout.split() == ['ruff', pin[1]], 'pip install -r requirements.txt'


def test_no_ruff_fails_with_what_to_install(monkeypatch):
    monkeypatch.setattr(ruff_check.shutil, 'which', lambda name: None)
    monkeypatch.setattr(ruff_check.importlib.util, 'find_spec', lambda name: None)
    with pytest.raises(RuffNotFound, match=r'pip install ruff=='):
        ruff_command()
