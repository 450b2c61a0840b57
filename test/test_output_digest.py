"""The outputs of ``simulate`` -> ``process`` pinned to stored digests.

A refactoring must leave every output bit-identical: each output topic of a processed bag is hashed
(log time and CDR bytes of every message) and compared with ``test/data/output_digests.json``. The
digests are specific to the numerical stack they were taken with (numpy and scipy versions), which the
file records; on another stack the test is skipped, since a different LAPACK or ufunc may round
differently.

A change that is meant to change the numbers regenerates the file, and says so in its commit::

    LIMU_UPDATE_DIGESTS=1 .venv/bin/python -m pytest test/test_output_digest.py
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
import scipy
from rosbags.rosbag2 import Reader

from limu_damping.cli.main import main

pytestmark = [pytest.mark.slow]

DIGESTS = Path(__file__).parent / 'data' / 'output_digests.json'

#: name -> (scenario, duration s, seed, process --set overrides)
CASES = {
    'vehicle_default': ('vehicle', 150, 7, []),
    'static_default': ('static', 150, 7, []),
    'vehicle_adaptive_hampel_ud': ('vehicle', 150, 8, ['secondary.damping_mode=adaptive',
                                                       'secondary.robust_kind=hampel',
                                                       'secondary.covariance_form=ud',
                                                       'primary.attitude_source=self_alignment']),
}


def _stack() -> dict:
    return {'numpy': np.__version__, 'scipy': scipy.__version__}


def topic_digests(bag: Path) -> dict[str, str]:
    """sha256 per topic over (log time, CDR bytes) of every message, in bag order."""
    hashes: dict[str, hashlib._Hash] = {}
    with Reader(bag) as reader:
        for conn, t_ns, raw in reader.messages():
            hashes.setdefault(conn.topic, hashlib.sha256()).update(
                int(t_ns).to_bytes(8, 'little') + bytes(raw))
    return {topic: h.hexdigest() for topic, h in sorted(hashes.items())}


def _run_case(tmp_path: Path, name: str) -> dict[str, str]:
    scenario, duration, seed, sets = CASES[name]
    raw, out = tmp_path / f'{name}_raw', tmp_path / f'{name}_out'
    assert main(['simulate', '--scenario', scenario, '--duration', str(duration), '--seed', str(seed),
                 '--out', str(raw), '--no-progress']) == 0
    args = ['process', str(raw), '--out', str(out), '--quiet']
    for item in sets:
        args += ['--set', item]
    assert main(args) == 0
    return topic_digests(out)


@pytest.mark.parametrize('name', sorted(CASES))
def test_outputs_match_the_stored_digest(tmp_path, name, capsys):
    got = _run_case(tmp_path, name)
    capsys.readouterr()
    if os.environ.get('LIMU_UPDATE_DIGESTS'):
        stored = json.loads(DIGESTS.read_text()) if DIGESTS.exists() else {}
        if stored.get('stack') != _stack():
            stored = {'stack': _stack(), 'cases': {}}
        stored['cases'][name] = got
        DIGESTS.write_text(json.dumps(stored, indent=1, sort_keys=True) + '\n')
        return
    stored = json.loads(DIGESTS.read_text())
    if stored['stack'] != _stack():
        pytest.skip(f"digests were taken with {stored['stack']}, this is {_stack()}")
    want = stored['cases'][name]
    assert sorted(got) == sorted(want), 'the set of output topics changed'
    changed = [topic for topic in want if got[topic] != want[topic]]
    assert not changed, f'outputs changed on {changed}'
