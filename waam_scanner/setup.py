from glob import glob

from setuptools import find_packages, setup

package_name = 'waam_scanner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='WAAM control maintainers',
    maintainer_email='maintainers@waam-control.org',
    description='Line-scanner profile publisher and profile processing into bead geometry.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'line_scanner = waam_scanner.line_scanner:main',
            'profile_processor = waam_scanner.profile_processor:main',
        ],
    },
)
