"""Setup for the twolink_cli ament_python package.

Unlike the node packages it has no setup.cfg redirect: its ``twolink`` script goes to
``<prefix>/bin``, which the workspace's setup.bash puts on PATH.
"""
from setuptools import find_packages
from setuptools import setup

package_name = 'twolink_cli'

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
    description='The twolink command-line tool.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': ['twolink = twolink_cli.main:main']},
)
