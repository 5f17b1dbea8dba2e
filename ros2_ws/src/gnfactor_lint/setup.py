from setuptools import find_packages, setup

package_name = 'gnfactor_lint'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        # ruff.toml: the workspace's lint settings, for packages built without the repository.
        ('share/' + package_name, ['package.xml', 'ruff.toml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='GNFactor ROS maintainers',
    maintainer_email='maintainers@gnfactor-ros.dev',
    description=(
        "Checks shared by the workspace's package tests: package.xml declares every import, "
        'ruff finds nothing.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'check_package_xml = gnfactor_lint.package_xml:main',
        ],
    },
)
