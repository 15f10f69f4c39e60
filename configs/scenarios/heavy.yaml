# Heavy load: the urban drive with the vehicle 30 % heavier than the calibration table assumes.
name: heavy
description: urban stop-and-go with mass +30 % (the table and the controller are not told)
config: ../reference.yaml
seed: 4
profile: urban
engage_at: 1.0
overrides:
  mass_scale: 1.3
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
expect:
  rmse_kmh_max: 0.6
  band_violations_max: 0
  overlap_max: 0
  unexpected_disengagements_max: 0
