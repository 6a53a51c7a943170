"""ament_python build description of ehas_kinematics."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_kinematics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/ehas_kinematics']),
        ('share/ehas_kinematics', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ehas developers',
    maintainer_email='ehas@example.invalid',
    description='Demand generation, inverse/forward kinematics and motion-plan publisher.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'motion_planner = ehas_kinematics:motion_planner',
            'forward_kinematics = ehas_kinematics:forward_kinematics',
        ],
    },
)
