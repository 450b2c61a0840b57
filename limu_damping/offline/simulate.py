"""Offline simulation into a bag: the simulator core in chunks, written as the ``rlg_simulator`` node
publishes it (``limu-damping simulate`` and ``limu-damping campaign`` run it).

No ROS graph: :class:`limu_damping.io.bag.BagWriter` writes the same topics, types, frames and
covariances as the node (Imu at the IMU rate, GPS at its rate, truth at ``truth_rate_hz``, /clock every
``publish_batch`` samples, as the node's timer does at real-time factor 1). Bag time = header stamp =
simulated time. The node's 1 Hz /diagnostics (live pacing health) has no offline meaning and is not
written. The values used are stored in the bag's metadata.yaml ``custom_data``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from limu_damping.params.spec import ParameterError
from limu_damping.params.topics import bag_name


def resolve_simulator_values(overrides: dict | None = None, params_file: Path | None = None) -> dict:
    """Validated SIMULATOR_SPECS values: ``config/simulator.yaml`` <- ``params_file`` <-
    ``overrides`` (parameter names), as ``simulate`` layers them (the live node's own parameters
    ignored); a bag needs ``duration_s`` > 0."""
    from limu_damping.params.simulator import simulator_values

    values = simulator_values(params_file, overrides)
    if values['duration_s'] <= 0:
        raise ParameterError("parameter 'duration_s' must be > 0 for a bag (0 = unbounded is "
                             'for the live node only)')
    return values


def write_bag(values: dict, out: Path, *, overwrite: bool = False, chunk_s: float = 10.0,
              progress: bool = True, compress: bool = False) -> dict:
    """Simulate with ``values`` (SIMULATOR_SPECS names) and write the bag ``out``.

    Returns
    -------
    dict
        Message counts per topic.
    """
    from limu_damping.core.sim.simulator import Simulator
    from limu_damping.io.bag import BagWriter, truth_odometry_arrays
    from limu_damping.params.simulator import simulator_config

    # Refuses an existing DIR before any work is done.
    writer = BagWriter(out, overwrite=overwrite, compress=compress)
    try:
        sim = Simulator(simulator_config(values))
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    dt = sim.dt
    var_w, var_a = sim.imu_noise_variances()
    cov_w = np.diag(np.broadcast_to(var_w, (3,))).ravel()
    cov_a = np.diag(np.broadcast_to(var_a, (3,))).ravel()
    v = values
    frame = v.get('frame_id', 'limu_link')
    world = v.get('world_frame_id', 'map')
    gps_frame = v.get('gps_frame_id', 'gps')
    # a node's relative names (the tables' defaults) become the bag's names here, as for the CLI
    def topic(name: str, default: str) -> str:
        value = v.get(name, default)
        return bag_name(value) if value else value
    clock_every = int(v.get('publish_batch', 10))
    publish_truth = bool(v.get('publish_truth', True))
    publish_clock = bool(v.get('publish_clock', True))
    n_chunk = max(1, int(round(chunk_s * sim.imu_rate_hz)))
    prev_truth = (0, np.zeros(3))

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=round(sim.duration_s, 3), unit='sim s', desc=f'simulate {v["scenario"]}',
                   file=sys.stderr, dynamic_ncols=True)
    with writer as bw:
        bw.set_custom_data('limu_damping.simulator_params', json.dumps(v, sort_keys=True))
        while True:
            chunk = sim.next_chunk(n_chunk)
            if chunk is None:
                break
            imu, tr, gps = chunk.imu, chunk.truth, chunk.gps
            # Low-rate messages first at equal stamps, as the node publishes them after the IMU
            # sample of the same stamp; the bag reader orders by time anyway.
            bw.write_imu(imu.t_ns, imu.dtheta_b / dt, imu.dv_b / dt,
                         topic=topic('imu_topic', '/limu/imu/raw'), frame_id=frame,
                         angular_velocity_covariance=cov_w, linear_acceleration_covariance=cov_a)
            if gps.t_ns.size:
                bw.write_navsatfix(gps.t_ns, gps.lla, gps.sigma_pos_enu, gps.status,
                                   topic=topic('gps_fix_topic', '/gps/fix'), frame_id=gps_frame)
                bw.write_twist_cov(gps.t_ns, gps.vel_n, gps.sigma_vel,
                                   topic=topic('gps_vel_topic', '/gps/vel'), frame_id=world)
            if publish_truth and tr.t_ns.size:
                odo = truth_odometry_arrays(tr, sim.lla0, *prev_truth)
                prev_truth = (int(tr.t_ns[-1]), tr.angle_b[-1].copy())
                bw.write_odometry(tr.t_ns, odo['pos_n'], odo['quat_nb'], odo['vel_b'],
                                  odo['omega_b'], topic=topic('truth_odometry_topic',
                                                              '/limu/truth/odometry'),
                                  frame_id=world, child_frame_id=frame)
                bw.write_vector3(tr.t_ns, tr.gyro_drift_b, frame_id=frame,
                                 topic=topic('truth_drift_topic', '/limu/truth/drift'))
                bw.write_vector3(tr.t_ns, tr.accel_bias_b, frame_id=frame,
                                 topic=topic('truth_accel_bias_topic', '/limu/truth/accel_bias'))
                bw.write_vector3(tr.t_ns, tr.angle_b, frame_id=frame,
                                 topic=topic('truth_angle_topic', '/limu/truth/angle'))
            if publish_clock:
                k = imu.t_ns // sim.dt_ns
                bw.write_clock(imu.t_ns[k % clock_every == 0])
            if bar is not None:
                bar.update(round(imu.t_ns.size * dt, 6))
    if bar is not None:
        bar.close()
    from limu_damping.io.bag import BagReader
    with BagReader(out) as br:
        return {name: info.count for name, info in br.topics.items()}
