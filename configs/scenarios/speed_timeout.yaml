# Speed reports stop: VEHICLE_SPEED_RPT disappears while cruising at 50 km/h.
# Expected: speed timeout after 5 periods (50 ms), throttle 0 in the detecting cycle, SAFE_STOP.
name: speed_timeout
description: the vehicle's speed report stops at 20 s (cruising at 50 km/h)
config: ../reference.yaml
seed: 6
profile: urban
engage_at: 1.0
duration: 30.0
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
faults:
  - {kind: drop, message: VEHICLE_SPEED_RPT, start: 20.0}
expect:
  fault_reaction_cycles_max: 1
  safe_state_s_max: 0.1
  final_state: SAFE_STOP
  overlap_max: 0
  unexpected_disengagements_max: 0
