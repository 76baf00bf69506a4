"""Build script of the stable_vf_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'stable_vf_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml') + glob('config/*.xml')
                                           + glob('config/*.rviz') + glob('config/*.json'))),
        (f'share/{PACKAGE}/launch', sorted(glob(f'{PACKAGE}/ros/launch/*.launch.py'))),
    ],
    # Only what pip may install safely next to an apt-installed ROS; the ROS wheels and the
    # pinned versions for a ROS-less machine live in .ci/requirements.txt.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='stable_vf_ros maintainers',
    maintainer_email='maintainers@stable-vf-ros.invalid',
    description='Stable vector-field motion learning and safe execution for ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'trainer = stable_vf_ros.ros.entry_points:trainer',
            'generator = stable_vf_ros.ros.entry_points:generator',
            'replay = stable_vf_ros.ros.entry_points:replay',
            'make_example_bag = stable_vf_ros.recordings.example_bag:main',
            'sim_arm = stable_vf_ros.ros.entry_points:sim_arm',
            'record_sim_demos = stable_vf_ros.ros.sim_demos:main',
        ],
    },
)
