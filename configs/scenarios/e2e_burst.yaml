# E2E corruption burst: 100 ms of VEHICLE_SPEED_RPT frames with a flipped bit (checksum no longer matches).
# Expected: three rejected frames in a row (safety.e2e_error_limit) -> E2E fault, throttle 0, SAFE_STOP.
name: e2e_burst
description: a 100 ms burst of corrupted speed reports at 20 s (cruising at 50 km/h)
config: ../reference.yaml
seed: 7
profile: urban
engage_at: 1.0
duration: 30.0
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
faults:
  - {kind: corrupt, message: VEHICLE_SPEED_RPT, start: 20.0, end: 20.1, byte_index: 0, xor_mask: 0x10}
expect:
  fault_reaction_cycles_max: 1
  safe_state_s_max: 0.05
  final_state: SAFE_STOP
  overlap_max: 0
  unexpected_disengagements_max: 0
