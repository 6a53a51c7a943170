"""ament_python build description of ehas_bringup."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/ehas_bringup']),
        ('share/ehas_bringup', ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        # the environment hook listed in colcon.pkg: setup.bash chains the project's Python environment
        ('share/' + package_name + '/hook', ['hook/ehas_environment.sh']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ehas developers',
    maintainer_email='ehas@example.invalid',
    description='Rig configurations, bringup, MCAP recorder, replay, analysis and the ehas command line.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = ehas_bringup:recorder',
            'rig_container = ehas_bringup:rig_container',
        ],
    },
)
