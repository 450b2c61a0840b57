"""Live == offline on every fault: the nodes feed the core one message at a time, ``process`` and
the fault suite in blocks; for every fault of ``limu-damping faults`` (and its combinations) the
two runs of the same faulted stream (the issue's cases among them: ``case3_jump_back_inside_a_block``
is a backwards jump 0.1 s into a 0.2 s block) agree on every rejection, reset, gap and re-alignment count
of both input paths, both processors and the GPS checks, and on the set of fault names logged.

The run is the fault suite's node emulation (:mod:`limu_damping.offline.fault_suite`: input paths,
processors, stages, GPS interleaved by arrival) on a short static stream at 200 Hz with the
secondary aligned from its parameters (9 s at 100 Hz, faults from 2 s, windows capped to fit), fed
in 0.2 s blocks up to 1.8 s, then on in blocks and, from a copy, sample by sample. ~1 s per fault.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

from limu_damping.core.sim.faults import FAULTS, Fault, GpsStream, combine
from limu_damping.offline.fault_suite import COMBINATIONS, _parse, _Pipeline

RATE_HZ = 100
DT_NS = 1_000_000_000 // RATE_HZ
DURATION_S = 9.0
START_S = 2.0
#: both runs are fed in blocks up to here (identical), then one of them sample by sample
SPLIT_S = 1.8
#: fault windows shortened to fit the run; the long gap and outage stay longer than the
#: secondary's gap and outage limits (realign_gap_s 5 s, gps_outage_s 5 s)
CAP_S = {'gap_60s': 6.0, 'gps_outage_300s': 6.0, 'time_jump_back': 3.0, 'gps_step_20s': 4.0,
         'gps_late': 4.0, 'gps_out_of_order': 4.0, 'stamp_jitter': 4.0, 'accel_bias_step': 4.0,
         'gps_no_fix': 4.0, 'gps_nan': 4.0, 'gps_cov_nan': 4.0, 'gps_cov_negative': 4.0,
         'stuck_axis': 3.0,
         'gap_10ms': 0.06}        # 6 samples at 100 Hz: beyond the primary's gap_factor 5
#: spikes well beyond the 100 Hz run's one-step residual (10 rad/s over one sample)
MAGNITUDE = {'spike': 0.1, 'spike_burst': 0.1}

RUNS = [(n, [Fault(n, START_S, CAP_S.get(n), MAGNITUDE.get(n))]) for n in FAULTS]
RUNS += [(label, [_parse(n, START_S) for n in names]) for label, names in COMBINATIONS
         if 'gps_outage_300s:60' not in names]
RUNS += [('combo_gps_outage+stuck_axis', [Fault('gps_outage_300s', START_S, 6.0),
                                          Fault('stuck_axis', START_S + 1.0, 3.0)])]


@pytest.fixture(scope='module')
def stream():
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.offline.process import (
        primary_config_of,
        primary_values,
        secondary_config_of,
        secondary_values,
    )
    from limu_damping.params import input_health as health_params
    from limu_damping.params.simulator import simulator_config
    sim = simulate_all(simulator_config({'scenario': 'static', 'duration_s': DURATION_S, 'seed': 3,
                                         'imu_rate_hz': RATE_HZ, 'gps_outlier_probability': 0.0}))
    pv = primary_values(overrides={'imu_rate_hz': float(RATE_HZ)})
    lla0 = sim.truth.lla[0]
    sv = secondary_values(gps_lla0=lla0, overrides={'alignment': 'parameters',
                                                    'nominal_imu_rate_hz': float(RATE_HZ)})
    hv = health_params.default_values(gps=True)
    hv['imu_lag_s'] = sv['imu_lag_s']
    mk = (primary_config_of(pv), secondary_config_of(sv),
          health_params.to_core(hv, DT_NS * 1e-9, pv['time_jump_back_s']), DT_NS,
          int(round(pv['gap_factor'] * DT_NS)), int(round(sv['max_gap_s'] * 1e9)))
    return sim, mk


def _drive(pipe, fs, a0: int, a1: int, block: int, lo: int = 0):
    """Samples ``a0:a1`` of the faulted streams ``fs`` into ``pipe`` in blocks of ``block``, each
    GPS message before the first block that ends after its arrival (as FaultSuite._drive); returns
    the GPS messages fed so far."""
    w, f = fs.dtheta_b / (DT_NS * 1e-9), fs.dv_b / (DT_NS * 1e-9)
    order = np.argsort(fs.gps.arrival_ns, kind='stable')
    arr = fs.gps.arrival_ns[order]
    for a in range(a0, a1, block):
        b = min(a + block, a1)
        hi = max(lo, int(np.searchsorted(arr, int(fs.wall_ns[b - 1]), side='right')))
        idx = [int(k) for k in order[lo:hi]]
        lo = hi
        pipe.feed(fs.t_ns[a:b], w[a:b], f[a:b], fs.wall_ns[a:b],
                  [(fl, m[a:b]) for fl, m in fs.msg_faults], fs.gps, idx)
    return lo


def _finish(pipe):
    pipe.p1.finish()
    pipe.p2.finish()
    pipe.sec.flush()
    return pipe


def _counts(pipe) -> dict:
    """Every count of the run that is a rejection, a reset, a gap or a state change."""
    prim = pipe.prim.status()
    sec = {k: v for k, v in pipe.sec.counts.items() if k not in ('imu', 'epochs')}
    return {'primary_input': pipe.p1.counts, 'secondary_input': pipe.p2.counts,
            'primary': {'rejected': prim['rejected'], 'resets': prim['resets'], 'gaps': prim['gaps'],
                        'samples': prim['samples']},
            'secondary': sec, 'gps': dict(pipe.gps.counts),
            'names': sorted({k for _, k in pipe.events}), 'nan_outputs': pipe.nan_outputs}


@pytest.mark.parametrize('label,faults', RUNS, ids=[r[0] for r in RUNS])
def test_block_and_sample_runs_agree_on_every_count(stream, label, faults):
    sim, mk = stream
    imu = sim.imu
    fs = combine(imu.t_ns, imu.dtheta_b, imu.dv_b, GpsStream.from_simulator(sim.gps), faults,
                 int(imu.t_ns[0]) - DT_NS, wall_ns=imu.t_ns)
    block = int(round(0.2 * RATE_HZ))
    split = int(round(SPLIT_S * RATE_HZ))
    assert fs.t_ns[split] < START_S * 1e9 and split % block == 0
    pipe = _Pipeline(*mk)
    lo = _drive(pipe, fs, 0, split, block)
    other = copy.deepcopy(pipe)
    _drive(pipe, fs, split, fs.t_ns.size, block, lo)
    _drive(other, fs, split, fs.t_ns.size, 1, lo)
    blocks, samples = _counts(_finish(pipe)), _counts(_finish(other))
    assert blocks == samples
    # the fault did something the run names (a clean stream names nothing)
    assert blocks['names'], label
