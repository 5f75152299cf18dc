"""Setup for twolink_bringup: the launch description, the parameter file and the node
container (``ros2 run twolink_bringup container --nodes ...``)."""
from glob import glob

from setuptools import setup

package_name = 'twolink_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.xml')),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')
                                                 + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='twolink developers',
    maintainer_email='twolink-dev@example.org',
    description='Launch description, parameter file and node container of the twolink graph.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'container = twolink_bringup.container:main',
        ],
    },
)
