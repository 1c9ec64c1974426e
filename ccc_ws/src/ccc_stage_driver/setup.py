from glob import glob

from setuptools import find_packages, setup

package_name = 'ccc_stage_driver'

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
    description='Stage driver node: amplifier and capacitive-sensor I/O through a backend (the ccc_sim stage now), lockstep /clock, safety ramp, diagnostics.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'stage_driver = ccc_stage_driver.driver_node:main',
        ],
    },
)
