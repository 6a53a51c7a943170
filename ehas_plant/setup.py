"""ament_python build description of ehas_plant."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/ehas_plant']),
        ('share/ehas_plant', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ehas developers',
    maintainer_email='ehas@example.invalid',
    description='Emulated electrohydraulic rig: cylinder, valve and pump physics, LVDT and transducer models, cRIO-like I/O module.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant = ehas_plant:plant',
            'io_module = ehas_plant:io_module',
        ],
    },
)
