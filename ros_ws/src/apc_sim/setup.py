"""Setuptools packaging for the apc_sim ROS 2 (ament_python) package."""

from setuptools import find_packages, setup

package_name = 'apc_sim'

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
    description='MuJoCo simulator node of the APC amphibious quadruped',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = apc_sim.sim_node:main',
        ],
    },
)
