# Driver brake override: the driver presses the brake (25 %) for 2 s while the bridge cruises at 50 km/h.
# Expected: OFF at the first DRIVER_RPT showing it, and no command frame with ENABLE = 1 afterwards.
name: driver_override
description: the driver brakes at 20 s; the bridge must hand the car back at once
config: ../reference.yaml
seed: 8
profile: urban
engage_at: 1.0
duration: 30.0
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
  - {start: 20.0, end: 22.0, brake_pct: 25}
expect:
  fault_reaction_cycles_max: 1
  safe_state_s_max: 0.05
  enable_after_override_max: 0
  final_state: READY
  overlap_max: 0
  unexpected_disengagements_max: 0
