"""ament_python package limu_damping (also pip-installable for the PyPI ROS 2 path)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'limu_damping'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/config/campaigns', glob('config/campaigns/*.yaml')),
        ('share/' + package_name + '/config/profiles', glob('config/profiles/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    # Minimums: Ubuntu 24.04's versions (package.xml says the same; test_package checks they agree).
    # colcon does not install these: apt (rosdep) and pip into a venv do (docs/jazzy.md).
    python_requires='>=3.11',
    install_requires=[
        'setuptools',
        'numpy>=1.26.4',
        'scipy>=1.11.4',
        'PyYAML>=6.0.1',
        'matplotlib>=3.6.3',
        'tqdm>=4.66.2',
        'rosbags>=0.11.9',
        'pymap3d>=3.2.0',
        'AllanTools>=2024.6',
        'dask>=2023.12.1',
        'distributed>=2023.12.1',
        'pyarrow>=14.0.2',
    ],
    extras_require={'numba': ['numba>=0.59.1']},
    zip_safe=True,
    maintainer='limu_damping developers',
    maintainer_email='limu-damping@example.com',
    description='Adaptive robust damping of laser strapdown IMU errors (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'rlg_simulator = limu_damping.nodes.rlg_simulator:main',
            'primary_processing = limu_damping.nodes.primary_processing:main',
            'secondary_processing = limu_damping.nodes.secondary_processing:main',
            'bag_replay = limu_damping.nodes.bag_replay:main',
            'limu-damping = limu_damping.cli.main:main',
            'precompile = limu_damping.cli.precompile:main',
        ],
    },
)
