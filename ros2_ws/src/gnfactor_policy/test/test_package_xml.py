"""package.xml declares every import of this package (gnfactor_lint.package_xml)."""

from pathlib import Path

from gnfactor_lint.package_xml import check_package


def test_package_xml_declares_every_import():
    problems = check_package(Path(__file__).resolve().parents[1])
    assert not problems, 'undeclared imports:\n' + '\n'.join(problems)
