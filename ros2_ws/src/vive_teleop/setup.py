from glob import glob

from setuptools import find_packages, setup

package_name = 'vive_teleop'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description=(
        'VIVE-controller teleoperation of the xArm: the controller, its mapping to servo targets '
        'and keyframe marks, and its calibration.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vive = vive_teleop.vive_node:main',
            'teleop = vive_teleop.teleop_node:main',
            'calibrate = vive_teleop.calibrate_command:main',
        ],
    },
)
