"""Launch the LIMU damping pipeline: simulator (or bag replayer) -> primary -> secondary.

    ros2 launch limu_damping pipeline.launch.py scenario:=vehicle duration_s:=600
    ros2 launch limu_damping pipeline.launch.py source:=bag bag:=/path/to/bag rate:=1.0

Each node runs as its own process with its YAML parameters from share/limu_damping/config.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import LaunchConfigurationEquals
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = 'limu_damping'


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    use_sim_time = LaunchConfiguration('use_sim_time')
    args = [
        DeclareLaunchArgument('source', default_value='simulator',
                              description='simulator | bag: where /limu/imu/raw and /gps/* come from'),
        DeclareLaunchArgument('scenario', default_value='vehicle',
                              description='simulator scenario: static | turntable | vehicle'),
        DeclareLaunchArgument('duration_s', default_value='600.0',
                              description='simulated duration in seconds (0 = run until stopped)'),
        DeclareLaunchArgument('seed', default_value='1', description='simulator random seed'),
        DeclareLaunchArgument('bag', default_value='', description='rosbag2 folder to replay (source:=bag)'),
        DeclareLaunchArgument('rate', default_value='1.0', description='bag replay rate factor'),
        DeclareLaunchArgument('use_sim_time', default_value='true',
                              description='follow /clock from the simulator or the replayer'),
    ]
    simulator = Node(
        package=PACKAGE, executable='rlg_simulator', name='rlg_simulator', output='screen',
        parameters=[os.path.join(config, 'simulator.yaml'),
                    {'scenario': LaunchConfiguration('scenario'),
                     'duration_s': LaunchConfiguration('duration_s'),
                     'seed': LaunchConfiguration('seed')}],
        condition=LaunchConfigurationEquals('source', 'simulator'))
    replay = Node(
        package=PACKAGE, executable='bag_replay', name='bag_replay', output='screen',
        parameters=[{'bag': LaunchConfiguration('bag'), 'rate': LaunchConfiguration('rate')}],
        condition=LaunchConfigurationEquals('source', 'bag'))
    primary = Node(
        package=PACKAGE, executable='primary_processing', name='primary_processing', output='screen',
        parameters=[os.path.join(config, 'primary.yaml'), {'use_sim_time': use_sim_time}])
    secondary = Node(
        package=PACKAGE, executable='secondary_processing', name='secondary_processing', output='screen',
        parameters=[os.path.join(config, 'secondary.yaml'), {'use_sim_time': use_sim_time}])
    return LaunchDescription(args + [simulator, replay, primary, secondary])
