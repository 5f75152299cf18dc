"""Setup for the twolink_trajectory ament_python package."""
from setuptools import find_packages
from setuptools import setup

package_name = 'twolink_trajectory'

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
        'Trajectory generator node: set point, sinusoid and the paper Fig. 6-8 joint-'
        'space moves.'),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'trajectory_generator = twolink_trajectory.trajectory_node:main',
        ],
    },
)
