"""numba for the compiled loops of the primary level, or a stand-in when it is not there.

``HAVE_NUMBA`` is False when numba is not importable or ``LIMU_DAMPING_NO_NUMBA=1`` is set; the callers
then use their numpy references (the same numbers: tested). No fast-math anywhere: IEEE results equal
the Python ones. Compiled code is cached in ``__pycache__`` (``cache=True``): the first import on a
machine compiles (about 20-30 s on a loaded 2-core machine), later processes load the cache (about
0.5 s).

numba checks a cached function against the time stamp of its own source file only, while the code of
the jitted functions it calls is compiled into it: a caller in another file than its callee needs
:func:`sources_digest` to notice an edit of the callee (see
:mod:`limu_damping.core.primary.channel_kernels`).
"""
from __future__ import annotations

import hashlib
import os
from types import ModuleType

__all__ = ['HAVE_NUMBA', 'njit', 'sources_digest']


def _disabled() -> bool:
    return os.environ.get('LIMU_DAMPING_NO_NUMBA', '') not in ('', '0')


try:
    if _disabled():
        raise ImportError('disabled by LIMU_DAMPING_NO_NUMBA')
    from numba import njit
    HAVE_NUMBA = True
except ImportError:          # a ROS machine without numba: the numpy references are used instead
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        """Identity decorator (the functions are not called without numba)."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def sources_digest(*modules: ModuleType) -> str:
    """sha256 over the source files of ``modules`` in order ('' when a source is not readable)."""
    h = hashlib.sha256()
    for m in modules:
        try:
            with open(m.__file__, 'rb') as f:
                h.update(f.read())
        except (OSError, TypeError):
            return ''
    return h.hexdigest()
