#!/usr/bin/env python3
"""Write the ROS URDF (urdf/xarm6_with_gripper.urdf) from the sim's render URDF.

The render URDF (xarm_sim_bridge/robot/xarm6_with_gripper.urdf) keeps mesh paths relative to
itself because pybullet loads it from the Python package; RViz and robot_state_publisher need
package:// URIs and link_tcp. `xarm_sim_bridge.robot_model.ros_urdf_text` makes that text;
this writes it (`--check`: exit 1 if the committed file differs, as test_robot_model does).
Run it after tools/make_render_model.py. Needs no ROS: only numpy and the package source.

Usage: python ros2_ws/src/xarm_sim_bridge/tools/make_ros_urdf.py [--check]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PACKAGE_ROOT))

from xarm_sim_bridge.robot_model import RENDER_URDF, ROS_URDF_RELATIVE, ros_urdf_text  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='compare, do not write')
    args = parser.parse_args()
    out = PACKAGE_ROOT / ROS_URDF_RELATIVE
    text = ros_urdf_text(RENDER_URDF.read_text())
    if args.check:
        same = out.is_file() and out.read_text() == text
        print(f'{out}: {"up to date" if same else "differs from the render URDF: regenerate"}')
        return 0 if same else 1
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
