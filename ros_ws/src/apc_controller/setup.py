"""Setuptools packaging for the apc_controller ROS 2 (ament_python) package."""

from setuptools import find_packages, setup

package_name = 'apc_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # numpy / mujoco / torch are pip-managed (see requirements.lock), not declared here.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='APC maintainers',
    maintainer_email='apc@example.com',
    description='Adaptive propulsion controller node of the APC stack',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'apc_node = apc_controller.apc_node:main',
            'recorder_node = apc_controller.recorder_node:main',
            'path_follower = apc_controller.path_follower_node:main',
        ],
    },
)
