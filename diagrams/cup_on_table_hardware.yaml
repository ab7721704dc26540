# The paper's real-robot experiment (Sec. VI-D): the velocity-level CQP of cup_on_table.yaml on
# the Poppy upper body through pypot, at 50 Hz (the Dynamixel drivers' limit). Run it with
# `vfi-drake hardware` (real robot) or `vfi-drake hardware --dry-run` (pypot's dummy robot);
# see docs/hardware.md before the first run on the robot.
base: cup_on_table.yaml
name: cup_on_table_hardware
controller:
  constrained: true      # CQP: every constraint of the base file is active
hardware:
  control_rate_hz: 50.0  # must equal 1 / time_step (0.02 s); a mismatch is a configuration error
  serial_port: null      # null: pypot scans every serial port for the 15 Dynamixel ids
  sync_read: true
  dry_run: false         # `--dry-run` switches this on
  max_speed_rad_s: 1.0   # per-step goal cap; the CQP's commands stay below ~0.2 rad/s here
  limit_margin_rad: 0.02
  watchdog_timeout_s: 0.2
  on_watchdog: hold
  on_shutdown: compliant # torque off at the end: support the robot (the arms drop)
  integrate_from: goal
  max_tracking_error_rad: 0.2
  # Start-up: a slow straight joint-space move to initial_positions, refused if it would put
  # collision geometry in contact (SceneGraph, table and cup included).
  move_to_initial: true
  initial_speed_rad_s: 0.3
  initial_tolerance_rad: 0.03
  check_initial_path: true
