from glob import glob

from setuptools import find_packages, setup

package_name = 'xarm_motion'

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
        'Keyframe pose to Pinocchio IK to Ruckig time-optimal joint trajectory for the UFACTORY '
        'xArm.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trajectory = xarm_motion.trajectory_node:main',
            'servo = xarm_motion.servo_node:main',
        ],
    },
)
