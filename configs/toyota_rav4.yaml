# dbw-bridge configuration for a real Toyota RAV4 (2017+ powertrain bus), decode and replay.
# The DBC is not part of dbw-bridge (opendbc's toyota_2017.dbc, MIT): pass it with
#   --dbc PATH/toyota_2017.dbc
# This DBC has no drive-by-wire pedal interface, so the config maps inputs only
# (decode and replay); the bridge never becomes READY with it.
# Not calibration: `dbw-bridge calibrate` needs the pedal positions in percent
# (inputs.driver_throttle_pedal and inputs.driver_brake_pedal), and neither this DBC
# nor this log gives them (measured on the comma2k19 segment with `dbw-bridge decode`,
# docs/calibration.md, "A real car's log"):
#   BRAKE (0x0A6, BRAKE_AMOUNT 0-255 without a unit) and CLUTCH (0x361, GAS_PEDAL_ALT):
#     no frames at all;
#   GAS_PEDAL_HYBRID (0x245) and BRAKE_2 (0x230): on can1 only, at 20 Hz like the
#     other IDs 0x210-0x248 there; GAS_PEDAL reads a constant 0.08: not this car's pedal;
#   PCM_CRUISE_2.BRAKE_PRESSED (0x1D3, can0, 31.5 Hz): 0 in all 1,890 frames (a flag,
#     not a position; the driver never brakes in the segment);
#   ACC_CONTROL.ACCEL_CMD (0x343, can0, 33.3 Hz, -2.364..+0.872 m/s^2): openpilot's
#     acceleration request, not a pedal position.
# The log's frames at 0x2C1 and 0x224 (can0) are not in this DBC. A DBC of the car that
# defines its pedal positions in percent, and a drive that brakes, are what calibration needs.
# No inputs.cruise_active either (with it, calibration leaves out what the car's own cruise
# control drove; docs/calibration.md): this DBC has no PCM_CRUISE (0x1D2), whose CRUISE_ACTIVE
# (bit 5 of byte 0) later opendbc DBCs define, though the log carries 0x1D2 on can0 at 31.5 Hz
# (read by hand in that layout: set in 1,606 of 1,890 frames, so the cruise control drove most
# of this segment); PCM_CRUISE_2.MAIN_ON is the main switch (1 throughout) and
# PCM_CRUISE_SM.CRUISE_CONTROL_STATE an enum at about 1 Hz (6 "enabled" in 53 of 62 frames),
# neither a flag of it driving (tests/calibrate/test_cruise_control_rav4.py). With a DBC that has it:
#   cruise_active: {message: PCM_CRUISE, signal: CRUISE_ACTIVE, timeout: 0.1}   # under inputs:
# SPEED and ACC_CONTROL are not used by a role but are received and their
# checksums checked and counted.

dbc: null
cycle_time: 0.01          # [s]

messages:
  SPEED:       {e2e: toyota}   # Toyota sum checksum in byte 7
  ACC_CONTROL: {e2e: toyota}   # openpilot's acceleration command, Toyota checksum
  WHEEL_SPEEDS: {e2e: none}
  GEAR_PACKET:  {e2e: none}
  KINEMATICS:   {e2e: none}

# This DBC gives WHEEL_SPEEDS and GEAR_PACKET no checksum or counter: the speed and the gear are
# taken unprotected, and every start says so (docs/safety.md, "Acknowledged reductions").
acknowledge:
  e2e_none: [WHEEL_SPEEDS, GEAR_PACKET]

inputs:
  speed:
    message: WHEEL_SPEEDS
    signals: [WHEEL_SPEED_FL, WHEEL_SPEED_FR, WHEEL_SPEED_RL, WHEEL_SPEED_RR]
    combine: mean
    timeout: 0.05           # [s] the DBC has no cycle times
  gear:
    message: GEAR_PACKET
    signal: GEAR
    timeout: 1.5            # [s] GEAR_PACKET comes irregularly (gaps up to 1.03 s in the comma2k19 log)
    values: {D: drive, S: drive, N: neutral, R: reverse, P: park}
  long_accel:
    message: KINEMATICS
    signal: ACCEL_X
    timeout: 0.1            # [s]

# no outputs: the bridge cannot drive this car through this DBC
