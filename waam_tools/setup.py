from glob import glob

from setuptools import find_packages, setup

package_name = 'waam_tools'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='WAAM control maintainers',
    maintainer_email='maintainers@waam-control.org',
    description='The waam command line: graph bring-up, build goals, campaigns, training, '
                'in-process closed-loop runs, replay, reports and benchmarks.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'waam = waam_tools.cli:main',
        ],
    },
)
