"""ruff finds nothing in this package: lint and format (gnfactor_lint.ruff_check)."""

from pathlib import Path

from gnfactor_lint.ruff_check import check_package


def test_ruff_finds_nothing():
    findings = check_package(Path(__file__).resolve().parents[1])
    assert not findings, f'ruff (`ruff format` and `ruff check --fix` fix most):\n{findings}'
