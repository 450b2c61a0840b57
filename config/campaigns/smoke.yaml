# The smallest useful campaign: two damping modes x two seeds on a 60 s drive with a 10 s GPS outage.
# `limu-damping campaign config/campaigns/smoke.yaml --out out/smoke` (docs/campaigns.md); a test
# runs it, its drive halved to 30 s, on 1 and on 2 workers and compares the tables.
name: smoke
description: >
  Damping modes full and partial on a 60 s vehicle run (20 s at rest, a 15 s stationary alignment,
  a 10 s GPS outage from t = 40 s), seeds 1 and 2.
scenarios:
  - name: vehicle_60s
    scenario: vehicle
    set:
      simulator.duration_s: 60.0
      simulator.vehicle_initial_stationary_s: 20.0
      simulator.gps_outage_windows_s: [40.0, 10.0]
      secondary.alignment_duration_s: 15.0
seeds: [1, 2]
grid:
  secondary.damping_mode: [full, partial]
summary:
  metrics: [secondary.horizontal_rms_m, secondary.max_outage_drift_m, 'secondary.attitude_rms_deg[2]',
            secondary.anees]
