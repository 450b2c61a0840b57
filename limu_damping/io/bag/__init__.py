"""rosbag2 (MCAP) bags through rosbags: the topic table, a bulk writer and a whole-array reader.

No ROS graph is needed: bags are written and read with ``rosbags`` (typestore ``ROS2_JAZZY``), and
``ros2 bag info/play`` and Foxglove open them. This module is the one import for callers; the parts
live in :mod:`limu_damping.io.bag.topics` (topics, frames, stamps, :class:`BagError`),
:mod:`limu_damping.io.bag.writer` (:class:`BagWriter`) and :mod:`limu_damping.io.bag.reader`
(:class:`BagReader`).
"""
from limu_damping.io.bag.reader import BagReader, TopicInfo
from limu_damping.io.bag.topics import (
                                        GPS_FRAME,
                                        IMU_FRAME,
                                        NAVSAT_COVARIANCE_TYPE_DIAGONAL_KNOWN,
                                        NAVSAT_SERVICE_GPS,
                                        SIMULATOR_TOPICS,
                                        TOPICS,
                                        TYPESTORE,
                                        WORLD_FRAME,
                                        BagError,
                                        InputBagError,
                                        InputTopicError,
                                        OutputRefusedError,
                                        stamp,
                                        stamp_ns,
                                        truth_odometry_arrays,
)
from limu_damping.io.bag.writer import BagWriter, check_output_dir

__all__ = ['TOPICS', 'SIMULATOR_TOPICS', 'IMU_FRAME', 'WORLD_FRAME', 'GPS_FRAME',
           'NAVSAT_COVARIANCE_TYPE_DIAGONAL_KNOWN', 'NAVSAT_SERVICE_GPS', 'TYPESTORE', 'BagError',
           'InputBagError', 'InputTopicError', 'OutputRefusedError', 'check_output_dir', 'stamp', 'stamp_ns',
           'truth_odometry_arrays', 'BagReader', 'TopicInfo', 'BagWriter']
