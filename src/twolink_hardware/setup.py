"""Setup for the twolink_hardware ament_python package (a library: no executables)."""
from setuptools import find_packages
from setuptools import setup

package_name = 'twolink_hardware'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='twolink developers',
    maintainer_email='twolink-dev@example.org',
    description='Firmware core on the host, the virtual MCU and the serial link of the bridge.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
)
