# Highway: on-ramp to 100 km/h, 120 km/h stretch, slower traffic at 80 km/h, exit to a stop (~3.5 min).
name: highway
description: highway speeds on the reference vehicle (power-limited acceleration at 120 km/h)
config: ../reference.yaml
seed: 2
profile: highway
engage_at: 1.0
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
expect:
  rmse_kmh_max: 0.6
  band_violations_max: 0
  overlap_max: 0
  switches_per_min_max: 6
  unexpected_disengagements_max: 0
