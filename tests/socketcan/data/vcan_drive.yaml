# The short drive of tests/socketcan/test_daemon_vcan.py: `dbw-bridge sim --planner` runs it on vcan0
# against `dbw-bridge run`. Accelerate to 6 m/s, cruise (the injection tests run meanwhile), stop,
# then the planner drops ENGAGE_REQUEST (ENGAGED -> OFF) before the sim ends.
name: vcan_drive
description: short drive for the SocketCAN daemon tests (VM)
config: ../../../configs/reference.yaml
seed: 1
profile: vcan_drive.csv
engage_at: 1.0            # [s] profile time 0 is here too
engage_gaps: [[35.0, 1000.0]]
duration: 37.0
driver:                   # the driver holds the car on the brake until just before engagement
  - {start: 0.0, end: 0.9, brake_pct: 30}
expect:                   # the VM test checks the tracking itself, from candump
  overlap_max: 0
