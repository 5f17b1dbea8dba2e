from glob import glob

from setuptools import find_packages, setup

package_name = 'gnfactor_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (
            'share/' + package_name + '/config',
            glob('config/*.yaml') + glob('config/*.xml') + glob('config/*.rviz'),
        ),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description=(
        'Configs, graph start-up, collection and evaluation commands for GNFactor on the xArm.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'demo = gnfactor_bringup.demo:main',
            'motion_tour = gnfactor_bringup.motion_tour:main',
            'tasks = gnfactor_bringup.tasks_command:main',
            'collect = gnfactor_bringup.collect_command:main',
            'evaluate = gnfactor_bringup.evaluate_command:main',
            'graph = gnfactor_bringup.graph_command:main',
            'compare_evaluations = gnfactor_bringup.compare_evaluations:main',
        ],
    },
)
