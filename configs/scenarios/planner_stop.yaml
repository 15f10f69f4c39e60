# Planner stops sending: LON_TARGET disappears at 20 s (cruising at 50 km/h).
# Expected: target timeout after 5 periods (100 ms), throttle 0, SAFE_STOP held to standstill.
name: planner_stop
description: the upstream planner goes silent at 20 s
config: ../reference.yaml
seed: 9
profile: urban
engage_at: 1.0
duration: 30.0
driver:
  - {start: 0.0, end: 0.9, brake_pct: 30}
faults:
  - {kind: stop_node, node: planner, start: 20.0}
expect:
  fault_reaction_cycles_max: 1
  safe_state_s_max: 0.15
  final_state: SAFE_STOP
  overlap_max: 0
  unexpected_disengagements_max: 0
