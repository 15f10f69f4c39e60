# Nominal urban drive: the built-in stop-and-go profile (50, 30, 40 km/h legs, 5 stops, ~2 min).
# This is what `dbw-bridge bench` runs without arguments (and tools/demo).
name: urban
description: nominal urban stop-and-go on the reference vehicle
config: ../reference.yaml
seed: 1
profile: urban
engage_at: 1.0            # [s] the planner raises ENGAGE_REQUEST; profile time 0 is here too
driver:                   # the driver holds the car on the brake until just before engagement
  - {start: 0.0, end: 0.9, brake_pct: 30}
expect:
  rmse_kmh_max: 0.3
  band_violations_max: 0
  overlap_max: 0
  switches_per_min_max: 6
  unexpected_disengagements_max: 0
