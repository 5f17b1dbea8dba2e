from glob import glob

from setuptools import find_packages, setup

package_name = 'gnfactor_episodes'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description='The episode dataset format: rosbag2 (MCAP) demonstration bags, their recorder, '
    'readers, keyframe events and the collection index.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'record = gnfactor_episodes.record_node:main',
        ],
    },
)
