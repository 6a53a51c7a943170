"""ament_python build description of ehas_control."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/ehas_control']),
        ('share/ehas_control', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ehas developers',
    maintainer_email='ehas@example.invalid',
    description='Valve controllers of the thesis (PI, CFFPI, OSFFPI), parameter identification and stability analysis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'valve_controller = ehas_control:valve_controller',
        ],
    },
)
