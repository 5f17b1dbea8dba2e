"""ruff finds nothing in the Python outside the packages: tests/, benchmarks/, scripts/.

The packages check themselves (each test/test_lint.py); this is the same check
(gnfactor_lint.ruff_check) with the repository's root ruff.toml. No ROS graph.
"""

from pathlib import Path

from gnfactor_lint.ruff_check import check

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing_in_tests_benchmarks_and_scripts():
    paths = [ROOT / 'tests', ROOT / 'benchmarks', *sorted((ROOT / 'scripts').glob('*.py'))]
    findings = check(paths, ROOT / 'ruff.toml', cwd=ROOT)
    assert not findings, f'ruff (`ruff format` and `ruff check --fix` fix most):\n{findings}'
