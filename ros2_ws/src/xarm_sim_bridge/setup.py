import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'xarm_sim_bridge'


def tree(source: str, target: str) -> list:
    """data_files entries installing every file under `source` at the same place under `target`."""
    entries = []
    for folder, _, files in sorted(os.walk(source)):
        if files:
            entries.append(
                (
                    os.path.join(target, os.path.relpath(folder, source)),
                    sorted(os.path.join(folder, f) for f in files),
                )
            )
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['robot/*.urdf', 'robot/meshes/**/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        # The ROS URDF (package:// mesh URIs, link_tcp) and the meshes it names, for RViz and
        # state_publisher: share/xarm_sim_bridge/urdf, share/xarm_sim_bridge/meshes/...
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
        *tree(package_name + '/robot/meshes', 'share/' + package_name + '/meshes'),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description=(
        'A pybullet xArm6 that looks to the ROS graph like the xArm driver and a RealSense '
        'camera, plus the simulated task suite.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = xarm_sim_bridge.sim_node:main',
            'state_publisher = xarm_sim_bridge.state_publisher_node:main',
        ],
    },
)
