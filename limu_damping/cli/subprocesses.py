"""Stopping the node processes that the demo, the benches and the tests start."""
from __future__ import annotations

import signal
import subprocess


def stop_processes(procs, timeout_s: float = 10.0) -> list:
    """SIGINT to every process still running (a node's clean shutdown), then wait for each; one that
    has not exited after ``timeout_s`` is killed.

    Returns each process's remaining captured stdout (``None`` where it was not piped).
    """
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    outs = []
    for p in procs:
        try:
            outs.append(p.communicate(timeout=timeout_s)[0])
        except subprocess.TimeoutExpired:
            p.kill()
            outs.append(p.communicate()[0])
    return outs
