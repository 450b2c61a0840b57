"""Topic names: relative names live, the package's bag layout offline, and the map between them.

Live, every node names its topics relative (``imu/raw``, ``gps/fix``, ``nav/odometry`` ...), so
they resolve in the node's namespace: :data:`DEFAULT_NAMESPACE` (``/limu``) unless the launch's
``namespace`` argument or ``--ros-args -r __ns:=/robot1`` says otherwise, and ``-r imu/raw:=...``
renames one. ``/diagnostics`` and ``/clock`` stay absolute (ROS convention).

A bag keeps the package's layout whatever namespace ran: the relative names under
:data:`BAG_NAMESPACE` (``/limu/imu/raw`` ...) except the GNSS receiver's, at the root
(``/gps/fix``, ``/gps/vel``), as ``limu-damping simulate`` and ``import`` write them. The offline
tools resolve a relative topic parameter with :func:`bag_name`; the replayer and the recorder map
between the two with :func:`relative_name` and :func:`bag_name`.
"""
from __future__ import annotations

from typing import Any, Mapping

#: Namespace of a node started without ``__ns`` (``ros2 run``, the in-process tools).
DEFAULT_NAMESPACE = '/limu'
#: Namespace of the package's topics in a bag.
BAG_NAMESPACE = '/limu'
#: Relative names a bag holds at the root instead of under :data:`BAG_NAMESPACE`.
ROOT_TOPICS = ('gps/fix', 'gps/vel')
#: Names that are the same in every namespace (never moved by the replayer or the recorder).
GLOBAL_TOPICS = ('/clock', '/diagnostics', '/rosout', '/parameter_events', '/tf', '/tf_static')


def _prefix(namespace: str) -> str:
    return namespace.rstrip('/') + '/'


def bag_name(name: str, namespace: str = BAG_NAMESPACE) -> str:
    """The bag's name of a topic a node names ``name`` (relative to ``namespace``, or absolute:
    unchanged)."""
    if name.startswith('/'):
        return name
    if name in ROOT_TOPICS:
        return '/' + name
    return _prefix(namespace) + name


def relative_name(recorded: str, namespace: str = BAG_NAMESPACE) -> str:
    """The name a node uses for the bag topic ``recorded``: relative for the package's layout under
    ``namespace`` (and :data:`ROOT_TOPICS`), the recorded name itself for :data:`GLOBAL_TOPICS`
    and anything else."""
    if recorded in GLOBAL_TOPICS:
        return recorded
    if recorded.startswith(_prefix(namespace)):
        return recorded[len(_prefix(namespace)):]
    if recorded.lstrip('/') in ROOT_TOPICS:
        return recorded.lstrip('/')
    return recorded


def in_namespace(resolved: str, namespace: str) -> str:
    """``resolved`` (a fully qualified name) relative to ``namespace`` when it lies inside it
    (:data:`GLOBAL_TOPICS` excepted), else unchanged; unchanged in the root namespace (whose
    names are the bag's as they are)."""
    if (resolved in GLOBAL_TOPICS or not namespace.strip('/')
            or not resolved.startswith(_prefix(namespace))):
        return resolved
    return resolved[len(_prefix(namespace)):]


def is_topic_parameter(name: str) -> bool:
    """A parameter that holds one topic name (``*_topic``)."""
    return name.endswith('_topic')


def bag_names(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` with every topic parameter as the bag names it (what an offline tool reads and
    writes)."""
    return {k: bag_name(v) if is_topic_parameter(k) and isinstance(v, str) and v else v
            for k, v in values.items()}
