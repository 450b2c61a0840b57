"""Shortened soak (bench/bench_soak.py): 45 s of simulated vehicle data through the live pipeline
(``limu-damping replay`` -> ``primary_processing`` -> ``secondary_processing``, one OS process each)
loses nothing on any hop, gives the offline outputs (``limu-damping process``), and the nodes'
resident memory stays flat after warm-up.

Replay at 1x with the replayer's flow control on (``flow_control:=on``): it plays at 1x while
the chain keeps up and holds the playback whenever the slowest output (/limu/drift,
/limu/nav/odometry) is more than 3 s of data behind, so no node ever falls beyond its 10 s input
queue. Without it 1x was lossless only while the machine kept up (at load 9-14: 1.5x lost 2/3 of
the raw Imu; a loaded CI run once got 26 510 of 45 000): the outcome depended on the load. Now a
busy machine makes the run longer, never lossy. Every publisher waits for its readers (the
replayer counts its matched subscribers; the nodes' output writers report theirs in /diagnostics
before the replay starts), and the replayer waits for every reader to acknowledge the end before
it exits (``ack_timeout_s``; it waited at most 2 s, and the last GPS fix of the run was lost at a
secondary still busy with its backlog). About 60 s wall unloaded (45 s of replay, node start-up,
simulation, offline reference and comparison): the slowest test of the file.

RSS bound: after 15 s of simulated warm-up (the smoother's and filters' buffers, DDS histories and
lazily compiled kernels are in place), growth over the remaining 30 s (30 000 Imu messages per node)
must stay under 3 MiB: a leak of 100 bytes per message shows. Slower leaks need the long run: the
secondary node keeping per-epoch records (26 MiB/h) would grow only 0.2 MiB in 30 s; bench_soak's
hour resolves them (its bound: < 5 MB).
"""
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.live, pytest.mark.slow]

pytest.importorskip('rclpy')

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))

import bench_soak  # noqa: E402

DURATION_S = 45.0
RATE = 1.0
WARMUP_S = 15.0
RSS_GROWTH_BOUND_MIB = 3.0


@pytest.fixture(scope='module')
def soak_run(tmp_path_factory):
    lines = []
    res = bench_soak.soak(DURATION_S, RATE, tmp_path_factory.mktemp('soak'), warmup_s=WARMUP_S,
                          sample_period_s=1.0, seed=3, flow_control='on',
                          log=lambda *a, **_: lines.append(' '.join(map(str, a))))
    bench_soak.report(res, log=lambda *a, **_: lines.append(' '.join(map(str, a))))
    res['text'] = '\n'.join(lines)
    print(res['text'])               # the figures, shown with pytest -s / -rP
    return res


def _why(res):
    return res['text'] + '\n' + '\n'.join(f'--- {k}\n{v[-2000:]}' for k, v in res['logs'].items())


def test_soak_no_drops(soak_run):
    res = soak_run
    assert res['replay_rc'] == 0, _why(res)
    # Every counter was read (the final diagnostics of both nodes arrived) and every hop balances.
    assert not res['unknown_hops'], _why(res)
    assert res['published']['/limu/imu/raw'] == res['n_in']['/limu/imu/raw'] == DURATION_S * 1000
    for what, sent, received in res['hops']:
        assert sent == received, (what, sent, received, _why(res))
    assert res['drops'] == 0


def test_soak_output_equals_offline(soak_run):
    cmp_ = soak_run['comparison']
    assert cmp_['imu_counts'][0] == cmp_['imu_counts'][1] == DURATION_S * 1000, _why(soak_run)
    assert cmp_['imu_ok'], _why(soak_run)
    assert cmp_['drift_ok'], _why(soak_run)
    # Aligned after 8 s, navigating at 10 Hz to the end, over a real drive.
    assert cmp_['nav_counts'][1] >= (DURATION_S - bench_soak.ALIGNMENT_S) * 10 - 10
    assert cmp_['travel_m'] > 100.0                      # observed 291 m
    assert cmp_['nav_ok'], _why(soak_run)


def test_soak_rss_flat_after_warmup(soak_run):
    res = soak_run
    for node, g in res['growth'].items():
        # Samples every second over the 30 s after warm-up.
        assert g['n'] >= 10, (node, g, _why(res))
        assert np.isfinite(g['growth_max']), (node, g)
        assert g['growth_max'] < RSS_GROWTH_BOUND_MIB, (node, g, _why(res))
