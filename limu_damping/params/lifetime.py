"""When a processing node ends by itself (shared by the primary and secondary nodes)."""
from __future__ import annotations

from limu_damping.params.spec import ParamSpec

__all__ = ['LIFETIME_SPECS']

LIFETIME_SPECS = [
    ParamSpec('end_with_input_s', 0.0, 'Exit (code 0) once every publisher of the IMU input is gone '
              'and no message arrived for this long, wall s: the queue is drained, so the node ends '
              'after its input with nothing lost (the launch file sets it); 0 = run until stopped',
              low=0.0, high=3600.0),
]
