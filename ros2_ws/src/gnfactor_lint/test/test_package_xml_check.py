"""gnfactor_lint.package_xml on small made-up packages: it names what is missing, and only that."""

from pathlib import Path

from gnfactor_lint.package_xml import check_package, main, read_declarations

PACKAGE_XML = """<?xml version="1.0"?>
<package format="3">
  <name>demo_pkg</name>
  {deps}
  <export><build_type>ament_python</build_type></export>
</package>
"""


def make_package(
    root: Path,
    deps: str,
    files: dict[str, str],
    requirements: str = 'ruckig==0.19.4\nsentence-transformers==5  # x\n',
) -> Path:
    package = root / 'src' / 'demo_pkg'
    (package / 'demo_pkg').mkdir(parents=True)
    (package / 'demo_pkg' / '__init__.py').write_text('')
    (package / 'package.xml').write_text(PACKAGE_XML.format(deps=deps))
    (root / 'requirements.txt').write_text(requirements)
    for name, text in files.items():
        path = package / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return package


def test_a_truthful_package_passes(tmp_path):
    package = make_package(
        tmp_path,
        """
  <exec_depend>rclpy</exec_depend>
  <depend>std_msgs</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- pip: ruckig; no rosdep key -->
  <!-- optional pip: openvr; hardware only -->
  <test_depend>python3-pytest</test_depend>
  <!-- test pip: sentence-transformers -->""",
        {
            'demo_pkg/node.py': 'from __future__ import annotations\nimport os, sys\n'
            'import rclpy.node\n'
            'from std_msgs.msg import String\nimport numpy as np\n'
            'import pinocchio as pin\nfrom . import helper\n'
            'from demo_pkg import helper\n'
            'def f():\n    import ruckig\n    try:\n        import openvr\n'
            '    except ImportError:\n        pass\n',
            'demo_pkg/helper.py': '',
            'test/test_node.py': 'import pytest\nimport numpy\nimport sentence_transformers\n'
            'import synthetic\nfrom demo_pkg.node import f\n',
            'test/synthetic.py': '',
            'setup.py': 'from setuptools import setup\n',
            'tools/regen.py': 'import fast_simplification\n',
        },
    )
    assert check_package(package) == []


def test_each_missing_declaration_is_named_with_file_line_and_key(tmp_path):
    # One line per file and import name (rclpy is imported twice in node.py).
    package = make_package(
        tmp_path,
        '<test_depend>python3-numpy</test_depend>',
        {
            'demo_pkg/node.py': 'import rclpy\n\nfrom tf2_msgs.msg import TFMessage\nimport numpy\n'
            'import yaml\nimport ruckig\nimport rclpy.node\n',
            'launch/x.launch.py': 'from launch_ros.actions import Node\n',
            'test/test_a.py': 'import pytest\nimport numpy\nimport sentence_transformers\n',
        },
    )
    assert check_package(package) == [
        'demo_pkg/demo_pkg/node.py:1: import rclpy needs <exec_depend>rclpy</exec_depend> '
        'in package.xml',
        'demo_pkg/demo_pkg/node.py:3: import tf2_msgs needs <exec_depend>tf2_msgs</exec_depend> '
        'in package.xml',
        # a test_depend does not cover runtime code
        'demo_pkg/demo_pkg/node.py:4: import numpy needs <exec_depend>python3-numpy</exec_depend> '
        'in package.xml',
        'demo_pkg/demo_pkg/node.py:5: import yaml needs <exec_depend>python3-yaml</exec_depend> '
        'in package.xml',
        'demo_pkg/demo_pkg/node.py:6: import ruckig needs <!-- pip: ruckig --> in package.xml '
        '(ruckig has no rosdep key)',
        'demo_pkg/launch/x.launch.py:1: import launch_ros needs '
        '<exec_depend>launch_ros</exec_depend> in package.xml',
        'demo_pkg/test/test_a.py:1: import pytest needs <test_depend>python3-pytest</test_depend> '
        'in package.xml',
        'demo_pkg/test/test_a.py:3: import sentence_transformers needs '
        '<!-- test pip: sentence-transformers --> in package.xml '
        '(sentence-transformers has no rosdep key)',
    ]


def test_import_names_map_to_rosdep_keys_not_to_themselves(tmp_path):
    package = make_package(
        tmp_path,
        '<exec_depend>cv2</exec_depend>',
        {'demo_pkg/a.py': 'import cv2\nimport PIL.Image\nimport pinocchio\n'},
    )
    needed = [p.split(' needs ')[1] for p in check_package(package)]
    assert needed == [
        '<exec_depend>python3-opencv</exec_depend> in package.xml',
        '<exec_depend>python3-pil</exec_depend> in package.xml',
        '<exec_depend>pinocchio</exec_depend> in package.xml',
    ]


def test_only_the_documented_comment_forms_count(tmp_path):
    package = make_package(
        tmp_path,
        """
  <!-- ruckig: pip only (requirements.txt) -->
  <!-- <exec_depend>python3-numpy</exec_depend> -->
  <!-- test pip: ruckig -->""",
        {'demo_pkg/a.py': 'import ruckig\nimport numpy\n'},
    )
    problems = check_package(package)
    assert len(problems) == 2
    assert 'import ruckig needs <!-- pip: ruckig -->' in problems[0]
    assert 'import numpy needs <exec_depend>python3-numpy' in problems[1]


def test_pip_comments_must_name_a_requirement(tmp_path):
    package = make_package(
        tmp_path,
        '<!-- pip: Ruckig, diffusers -->',
        {'demo_pkg/a.py': 'import ruckig\nimport diffusers\n'},
    )
    problems = check_package(package)
    assert len(problems) == 1
    assert '<!-- pip: diffusers --> names a package that' in problems[0]
    assert 'requirements.txt does not list' in problems[0]


def test_declarations_are_read_from_elements_and_comments(tmp_path):
    package = make_package(
        tmp_path,
        """
  <depend>a</depend><exec_depend> b </exec_depend><test_depend>c</test_depend>
  <!-- pip: Sentence_Transformers , x-y; note with pip: words -->""",
        {},
    )
    d = read_declarations(package / 'package.xml')
    assert (d.exec_keys, d.test_keys, d.pip_exec, d.name) == (
        {'a', 'b'},
        {'c'},
        {'sentence-transformers', 'x-y'},
        'demo_pkg',
    )


def test_command_line_exit_status(tmp_path, capsys):
    good = make_package(tmp_path / 'good', '', {'demo_pkg/a.py': 'import os\n'})
    bad = make_package(tmp_path / 'bad', '', {'demo_pkg/a.py': 'import numpy\n'})
    assert main([str(good)]) == 0
    assert main([str(good), str(bad)]) == 1
    assert 'import numpy needs' in capsys.readouterr().out


def test_this_package_declares_its_own_imports():
    assert check_package(Path(__file__).resolve().parents[1]) == []
