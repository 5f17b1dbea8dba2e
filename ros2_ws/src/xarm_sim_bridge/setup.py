from glob import glob

from setuptools import find_packages, setup

package_name = 'xarm_sim_bridge'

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
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description='A pybullet xArm6 that looks to the ROS graph like the xArm driver and a RealSense camera, plus the simulated task suite.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = xarm_sim_bridge.sim_node:main',
        ],
    },
)
