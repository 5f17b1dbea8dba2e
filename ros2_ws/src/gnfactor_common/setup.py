from setuptools import find_packages, setup

package_name = 'gnfactor_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description='The contract every GNFactor node shares: names, QoS, parameters, node start-up.',
    license='Apache-2.0',
)
