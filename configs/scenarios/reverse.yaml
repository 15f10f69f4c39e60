# Reverse manoeuvre: forwards ~14 m, stop, shift to R, reverse ~8 m, stop (built-in reverse_parking).
# The supervisor does not allow a gear change while engaged (gear mismatch -> SAFE_STOP), so the
# planner releases the bridge for the shift (engage_gaps), the driver holds the brake while the
# gearbox changes, and the planner engages again in reverse.
name: reverse
description: parking manoeuvre with a D -> R shift between two engagements
config: ../reference.yaml
seed: 10
profile: reverse_parking
engage_at: 1.0
engage_gaps:
  - [14.0, 18.4]          # profile stop 13..19 s; TARGET_DIRECTION flips at 16 s, the car shifts 1 s later
vehicle:
  params:
    follow_target_direction: true
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
  - {start: 14.1, end: 18.3, brake_pct: 30}   # holds the car while the planner has released it
expect:
  rmse_kmh_max: 0.6
  band_violations_max: 0
  overlap_max: 0
  stop_error_m_max: 0.5
  unexpected_disengagements_max: 0
  final_state: ENGAGED
