# Hills: the urban drive over +/-6 % grades (climbs, descents and stops on both).
name: hills
description: urban stop-and-go over +6 % and -6 % grades; the bridge sees the slope only through IMU pitch
config: ../reference.yaml
seed: 3
profile: urban
engage_at: 1.0
overrides:
  grade:                  # [[position_m, rise/run], ...], linear in between
    - [0, 0.0]
    - [40, 0.06]
    - [230, 0.06]
    - [290, -0.06]
    - [520, -0.06]
    - [580, 0.06]
    - [800, 0.06]
    - [860, -0.06]
    - [1100, -0.06]
    - [1160, 0.0]
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
expect:
  rmse_kmh_max: 0.6
  band_violations_max: 0
  overlap_max: 0
  unexpected_disengagements_max: 0
