"""Setup for the twolink_control ament_python package."""
from setuptools import find_packages
from setuptools import setup

package_name = 'twolink_control'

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
    description=(
        'Encoder/PWM driver bridge node, the PID + friction compensator controller '
        'node and the friction bench\'s open-loop PWM node.'),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'driver_bridge = twolink_control.driver_bridge_node:main',
            'controller = twolink_control.controller_node:main',
            'pwm_sweep = twolink_control.pwm_sweep_node:main',
        ],
    },
)
