import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'detctl_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['detctl_ros', 'detctl_ros.*', 'sim_bridge', 'sim_bridge.*',
                                    'policies', 'policies.*']),
    package_data={'policies': ['configs/*.yaml', 'configs/*/*.yaml'], 'sim_bridge': ['models/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ] + [  # the shipped actors: -p checkpoint:=package://detctl_ros/actors/<env> wherever the package is installed
        ('share/' + package_name + '/actors/' + os.path.basename(d),
         [os.path.join(d, f) for f in ('manifest.json', 'weights.safetensors', 'verification.json')
          if os.path.exists(os.path.join(d, f))])
        for d in sorted(glob('results/actors/*')) if os.path.exists(os.path.join(d, 'manifest.json'))
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='detctl_ros developers',
    maintainer_email='detctl@localhost',
    description='Deterministic deep-RL controllers served as ROS 2 nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'detctl = detctl_ros.cli:main',
            'sim_bridge = detctl_ros.sim_bridge_node:main',
            'policy_node = detctl_ros.policy_node:main',
            'sim_policy = detctl_ros.sim_policy_node:main',
            'trainer_node = detctl_ros.trainer_node:main',
        ],
    },
)
