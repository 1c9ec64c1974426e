from glob import glob

from setuptools import find_packages, setup

package_name = 'ccc_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ccc developers',
    maintainer_email='ccc@example.org',
    description='Simulated piezo XY stage (amplifier, hysteresis, creep, flexure, capacitive sensor, ADC/DAC), the offline experiment, bag recorder and report.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'ccc_experiment = ccc_sim.experiment:main',
            'bag_recorder = ccc_sim.recorder:main',
            'ccc_report = ccc_sim.report:main',
            'ccc_bringup = ccc_sim.bringup:main',
        ],
    },
)
