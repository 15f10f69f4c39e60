# Slow actuators: 100 ms more dead time on both pedals than the nominal vehicle.
name: slow_actuators
description: urban stop-and-go with throttle and brake dead times +100 ms
config: ../reference.yaml
seed: 5
profile: urban
engage_at: 1.0
overrides:
  extra_dead_time_s: 0.1
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
expect:
  rmse_kmh_max: 0.6
  band_violations_max: 0
  overlap_max: 0
  unexpected_disengagements_max: 0
