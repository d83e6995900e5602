from glob import glob

from setuptools import find_packages, setup

package_name = 'waam_model'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/models', glob('models/*.pt') + glob('models/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='WAAM control maintainers',
    maintainer_email='maintainers@waam-control.org',
    description='Learned WAAM process models (RNN, LSTM, GRU, NN-NARX), log-log baseline, prediction node and adaptive fine-tuning.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'rnn_prediction = waam_model.rnn_prediction:main',
            'model_adapter = waam_model.model_adapter:main',
        ],
    },
)
