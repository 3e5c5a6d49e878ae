# Deployment profile: the real SR-800 on socketcan:can0, conservative first-power-on limits.
# Use with:  hil run --config configs/robot-can0.yaml --torque-off      (wiring/scaling check)
#            hil run --config configs/robot-can0.yaml --controller pid  (first closed loop)
# Raise the limits step by step only after the torque-off check and a low-torque run.

loop:
  pacing: realtime
  duration_s: 10.0
  recv_timeout_s: 0.0006     # encoder frames must be in within 0.6 ms of SYNC
  missed_frames_trip: 3
  overruns_trip: 5
  stop_ramp_cycles: 50

realtime:
  sched_fifo: true
  priority: 80
  mlockall: true
  cpu: 1                     # isolate it: isolcpus=1 nohz_full=1 on the kernel command line
  gc_freeze: true
  require: true              # refuse to run without SCHED_FIFO, mlockall and affinity

bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000

protocol:
  heartbeat_timeout_ms: 250
  rpdo_loss_syncs: 5         # drives take the torque off 5 ms after the last torque frame
  abort_connection_option: 2 # disable voltage on communication loss

safety:
  torque_limit_nm: [10.0, 5.0]          # 10 % of the drives' max torque
  torque_slew_nm_per_cycle: [0.5, 0.25]
  position_margin_rad: 0.15             # stay 8.6° inside the joint limits

joints:
  - name: j1
    counts_per_rev: 8192
    gear_ratio: 50.0
    direction: 1
    zero_offset_counts: 0
    rated_torque_nm: 40.0
    max_torque_permille: 500            # the drive itself limits to 20 % of rated
    position_limit_rad: [-2.3, 2.3]
    speed_limit_rad_s: 1.0
  - name: j2
    counts_per_rev: 8192
    gear_ratio: 50.0
    direction: 1
    zero_offset_counts: 0
    rated_torque_nm: 20.0
    max_torque_permille: 500
    position_limit_rad: [-2.3, 2.3]
    speed_limit_rad_s: 1.0

trajectory:
  period_s: 40.0             # a quarter of eq. (60)'s speed: within the 10 / 5 N·m limits above
                             # (emulated: 5.1 / 4.2 N·m peak with PID); at 20 s joint 2 needs more
                             # than 5 N·m and the saturation trip stops the run
  approach_s: 5.0
  excitation:                # the first identification run, at low limits (docs/robot.md):
    centre_rad: [1.0, 1.0]   # where the arm stands (the approach to it is then short); swing ±0.5 rad
    amplitude_rad: [0.5, 0.5]
    max_speed_rad_s: [0.15, 0.1]    # viscous and Coulomb friction take most of the 10 / 5 N·m here
    max_accel_rad_s2: [0.5, 0.5]

log:
  dir: logs/robot

