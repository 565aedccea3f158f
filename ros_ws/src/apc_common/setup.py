"""Setuptools packaging for the apc_common ROS 2 (ament_python) package."""

from setuptools import find_packages, setup

package_name = 'apc_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # numpy is pip-managed (see requirements.lock), not declared here.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='APC maintainers',
    maintainer_email='apc@example.com',
    description='Robot definition, observation builder and ROS plumbing shared by the APC nodes',
    license='Apache-2.0',
)
