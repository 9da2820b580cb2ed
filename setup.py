"""Build script of the pfaco_ros ament_python package."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'pfaco_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'config', 'worlds'), glob('config/worlds/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pfaco_ros maintainers',
    maintainer_email='maintainers@pfaco-ros.org',
    description='PFACO path planner for UAVs as a ROS 2 Jazzy node',
    license='Apache-2.0',
    tests_require=['pytest'],
    # planner_node is a plain script, not an entry point: it takes signals from its first
    # statement on (scripts/planner_node says why).
    scripts=['scripts/planner_node'],
    entry_points={
        'console_scripts': [
            'pfaco_plan = pfaco_ros.plan:main',
            'plan_client = pfaco_ros.client:main',
        ],
    },
)
