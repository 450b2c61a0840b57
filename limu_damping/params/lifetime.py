"""When a node starts publishing (the input nodes: simulator, replayer) and when a processing node
ends by itself (primary, secondary)."""
from __future__ import annotations

from limu_damping.params.spec import ParamSpec

__all__ = ['LIFETIME_SPECS', 'start_specs']


def start_specs(start_delay_s: float) -> list[ParamSpec]:
    """``min_subscribers``, ``wait_timeout_s``, ``start_delay_s`` of an input node."""
    return [
        ParamSpec('min_subscribers', 1, 'Subscribers each IMU topic must have matched (and every '
                  'subscriber the graph shows on an output topic) before the first message is '
                  'published, at any rate: the primary subscribes once it is ready (numba kernels '
                  'compiled), so a first start loses nothing; 0 = publish at once', low=0, high=100),
        ParamSpec('wait_timeout_s', 0.0, 'Longest wait for those subscribers, wall s, then start '
                  'anyway with a warning; 0 = as long as it takes', low=0.0),
        ParamSpec('start_delay_s', start_delay_s, 'Pause after the subscribers matched, wall s: the '
                  'other side of discovery finishes (a volatile reader drops what a writer sent '
                  'before the reader matched it)', low=0.0, high=60.0),
    ]

LIFETIME_SPECS = [
    ParamSpec('end_with_input_s', 0.0, 'Exit (code 0) once every publisher of the IMU input is gone '
              'and no message arrived for this long, wall s: the queue is drained, so the node ends '
              'after its input with nothing lost (the launch file sets it); 0 = run until stopped',
              low=0.0, high=3600.0),
]
