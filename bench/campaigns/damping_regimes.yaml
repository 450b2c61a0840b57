# The regime study of the damping modes, reduced to fit a 2-core machine shared with other work:
# 2 cells x 6 modes x 3 seeds = 36 runs of 200 s (a run took ~14 s of CPU and, at the machine's
# load of 15-19 and nice 10, ~140 s of wall time: the full grid of the issue, 12 cells x 10 seeds of
# 500 s, would take days here).
# Results: bench/results/damping_regimes.md (bench/damping_regimes.py makes it from the table).
# Seeds 101-103 were not used to choose anything: the adaptive recursion's defaults came from the
# scalar loop of test/test_damping.py, the GPS noise estimator's from seed 3 (test: seed 21).
#   nice -n 10 limu-damping campaign bench/campaigns/damping_regimes.yaml --out out/damping_regimes --workers 1
#   .venv/bin/python bench/damping_regimes.py out/damping_regimes > bench/results/damping_regimes.md
name: damping_regimes
description: >
  200 s drives (60 s at rest, a 40 s stationary alignment, a 60 s GPS outage from t = 120 s).
  Cell "baseline": the shipped RLG, 1 Hz GPS with 3 % outliers of 30 m, the stationary alignment
  (the filter's model matched). Cell "heading_20deg": the same with the filter started from
  parameters with a 20 deg heading error it is told is 2 deg (sigma): a mismatch.
  Modes: open loop, full, partial with Lambda 0.5 / 0.9 / 0.99 for position, velocity and attitude
  (sensor groups 0.9 as shipped), adaptive (started at the shipped Lambda). Seeds 101-103.
scenarios:
  - name: drive_200s
    scenario: vehicle
    set:
      simulator.duration_s: 200.0
      simulator.vehicle_initial_stationary_s: 60.0
      simulator.gps_outage_windows_s: [120.0, 60.0]
      secondary.alignment_duration_s: 40.0
seeds: {first: 101, count: 3}
grid:
  cell:
    baseline: {}
    heading_20deg: {secondary.alignment: parameters, secondary.initial_heading_deg: 20.0,
                    secondary.initial_sigma_heading_deg: 2.0}
  mode:
    open_loop: {secondary.damping_mode: open_loop}
    full: {secondary.damping_mode: full}
    partial_0.5: {secondary.damping_mode: partial, secondary.damping_lambda_pos: 0.5,
                  secondary.damping_lambda_vel: 0.5, secondary.damping_lambda_att: 0.5}
    partial_0.9: {secondary.damping_mode: partial, secondary.damping_lambda_pos: 0.9,
                  secondary.damping_lambda_vel: 0.9, secondary.damping_lambda_att: 0.9}
    partial_0.99: {secondary.damping_mode: partial, secondary.damping_lambda_pos: 0.99,
                   secondary.damping_lambda_vel: 0.99, secondary.damping_lambda_att: 0.99}
    adaptive: {secondary.damping_mode: adaptive}
summary:
  metrics: [secondary.horizontal_rms_m, secondary.max_outage_drift_m, 'secondary.attitude_rms_deg[2]',
            secondary.anees]
  group_by: mode
