"""Launch the LIMU damping pipeline: simulator (or bag replayer) -> primary -> secondary.

    ros2 launch limu_damping pipeline.launch.py scenario:=vehicle duration_s:=600
    ros2 launch limu_damping pipeline.launch.py source:=bag bag:=/path/to/bag rate:=1.0
    ros2 launch limu_damping pipeline.launch.py namespace:=robot1      # a second pipeline beside
    ros2 launch limu_damping pipeline.launch.py source:=bag bag:=B sensor_profile:=industrial_mems

Each node runs as its own process in the namespace ``namespace`` (default ``limu``: /limu/imu/raw,
/limu/nav/odometry ...; ``namespace:=/`` for the root; /diagnostics and /clock are the same in every
namespace), with the sensor profile ``sensor_profile`` (share/limu_damping/config/profiles/) layered
over its own share/limu_damping/config/<node>.yaml, which the node reads itself: passing that file as
a parameter file would make every value in it explicit and so hide the profile. The input node
(simulator or replayer) waits for the primary to subscribe before it publishes anything, so a first
start that compiles the kernels loses no data. When the input node ends (the simulated duration or
the bag is over) or dies, the primary and then the secondary finish what they received and exit, and
the launch ends (``end_with_input:=false`` keeps them running). A wrong ``source`` or a missing
``bag`` ends the launch at once with one line saying so.
"""
import os

from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = 'limu_damping'
SOURCES = ('simulator', 'bag')
BOOLEANS = {'true': True, 'false': False}
END_IDLE_S = 2.0        # end_with_input: a node exits this long after the last message of its ended input


def _flag(context, name):
    value = LaunchConfiguration(name).perform(context).strip().lower()
    if value not in BOOLEANS:
        raise ValueError(f"{name}:={value!r} is not 'true' or 'false'")
    return BOOLEANS[value]


def _pipeline(context):
    """The nodes for the arguments' values (checked here: the launch stops with one line)."""
    source = LaunchConfiguration('source').perform(context)
    if source not in SOURCES:
        raise ValueError(f"source:={source!r} is not one of {', '.join(SOURCES)}")
    # relative, so that an enclosing PushRosNamespace still applies; '/' for the root (an empty
    # namespace would leave the nodes in their own default, /limu)
    namespace = LaunchConfiguration('namespace').perform(context).strip().strip('/') or '/'
    use_sim_time = _flag(context, 'use_sim_time')
    end_with_input = _flag(context, 'end_with_input')
    source_name = 'rlg_simulator' if source == 'simulator' else 'bag_replay'
    if source == 'simulator':
        source_node = Node(
            package=PACKAGE, executable='rlg_simulator', name='rlg_simulator', output='screen',
            namespace=namespace,
            parameters=[{'sensor_profile': LaunchConfiguration('sensor_profile'),
                         'scenario': LaunchConfiguration('scenario'),
                         'duration_s': LaunchConfiguration('duration_s'),
                         'seed': LaunchConfiguration('seed')}])
    else:
        bag = LaunchConfiguration('bag').perform(context)
        if not bag:
            raise ValueError('source:=bag needs bag:=/path/to/bag (a rosbag2 folder)')
        if not os.path.isdir(bag):
            raise ValueError(f'bag:={bag} is not a rosbag2 folder')
        source_node = Node(
            package=PACKAGE, executable='bag_replay', name='bag_replay', output='screen',
            namespace=namespace,
            parameters=[{'bag': bag, 'rate': LaunchConfiguration('rate')}])
    # end_with_input: each processing node exits once its input's publishers are gone and it has
    # taken everything they sent (end_with_input_s), the primary after the input node, the
    # secondary after the primary; the launch ends when no process is left
    ending = {'end_with_input_s': END_IDLE_S if end_with_input else 0.0}
    processing = [
        Node(package=PACKAGE, executable='primary_processing', name='primary_processing',
             output='screen', namespace=namespace,
             parameters=[{'sensor_profile': LaunchConfiguration('sensor_profile'),
                          'use_sim_time': use_sim_time, **ending}]),
        Node(package=PACKAGE, executable='secondary_processing', name='secondary_processing',
             output='screen', namespace=namespace,
             parameters=[{'sensor_profile': LaunchConfiguration('sensor_profile'),
                          'use_sim_time': use_sim_time, **ending}]),
    ]
    actions = [source_node, *processing]
    if end_with_input:
        actions.append(RegisterEventHandler(OnProcessExit(
            target_action=source_node,
            on_exit=[LogInfo(msg=f'{source_name} ended: the processing nodes finish its data, then '
                                 'exit (end_with_input:=false keeps them running)')])))
    return actions


def generate_launch_description():
    args = [
        DeclareLaunchArgument('source', default_value='simulator',
                              description='where the IMU and GPS come from: ' + ' | '.join(SOURCES)),
        DeclareLaunchArgument('namespace', default_value='limu',
                              description='namespace of the nodes and their topics (a second '
                                          'pipeline beside the first: namespace:=robot2; / = the '
                                          'root)'),
        DeclareLaunchArgument('scenario', default_value='vehicle',
                              description='simulator scenario: static | turntable | vehicle'),
        DeclareLaunchArgument('duration_s', default_value='600.0',
                              description='simulated duration in seconds (0 = run until stopped)'),
        DeclareLaunchArgument('seed', default_value='1', description='simulator random seed'),
        DeclareLaunchArgument('sensor_profile', default_value='navigation_rlg',
                              description='IMU profile of every node (config/profiles/): '
                                          'navigation_rlg | tactical_fog | industrial_mems | '
                                          'consumer_mems | a profile file'),
        DeclareLaunchArgument('bag', default_value='',
                              description='rosbag2 folder to replay (source:=bag)'),
        DeclareLaunchArgument('rate', default_value='1.0',
                              description='bag replay rate factor (0 = as fast as the chain '
                                          'accepts, lossless)'),
        DeclareLaunchArgument('use_sim_time', default_value='true',
                              description='processing nodes follow /clock from the simulator or '
                                          'the replayer: true | false'),
        DeclareLaunchArgument('end_with_input', default_value='true',
                              description='shut everything down when the simulator or replayer '
                                          'ends or dies: true | false'),
    ]
    return LaunchDescription(args + [OpaqueFunction(function=_pipeline)])
