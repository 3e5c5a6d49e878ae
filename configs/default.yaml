# Default run profile: the embedded SR-800 emulator, DTSMNAC, eq. (60), 30 s, lockstep.
# Every key here is a contract (docs/design.md §8): other profiles and `--set KEY=VALUE`
# override these values; a key that is not in this file is rejected.

loop:
  period_s: 0.001            # T0 of the paper, also the drives' 0x1006 cycle period
  pacing: lockstep           # lockstep | realtime
  duration_s: 30.0           # control cycles = duration_s / period_s (start-up not counted)
  recv_timeout_s: 0.0008     # bounded wait for the cycle's encoder frames (realtime)
  missed_frames_trip: 5      # consecutive cycles without a node's encoder frame -> safe stop
  overruns_trip: 10          # consecutive overruns -> safe stop (realtime)
  spin_us: 200               # realtime: sleep until this long before the deadline, then spin
  startup_timeout_s: 2.0     # seconds each start-up step gets: boot-up, the SDO configuration, operational
                             # heartbeats, each CiA 402 state, the start pose (monotonic on a real bus,
                             # robot time on the embedded emulator; never a count of cycles)
  stop_ramp_cycles: 20       # safe stop: torque ramps to zero over this many cycles
  progress: true             # progress bar on stderr (--no-progress turns it off)

realtime:                    # applied when loop.pacing = realtime
  sched_fifo: true
  priority: 80
  mlockall: true
  cpu: 1                     # CPU to pin the loop to; null = leave affinity alone
  gc_freeze: true
  require: false             # --require-rt: refuse to start unless every setting took effect

bus:
  interface: sr800sim        # any python-can interface; sr800sim = the embedded emulator
  channel: sr800
  bitrate: 1000000

protocol:                    # CiA 301/402 ids (docs/design.md §3)
  nodes: [1, 2]              # node id of joint 1, joint 2
  master_node_id: 127        # the bridge's own heartbeat is 0x700 + this id
  sync_id: 0x080
  sync_counter: true         # send the 1-byte CiA 301 SYNC counter (1..240)
  tpdo1_base: 0x180
  rpdo1_base: 0x200
  emcy_base: 0x080
  sdo_response_base: 0x580
  sdo_request_base: 0x600
  heartbeat_base: 0x700
  producer_heartbeat_ms: 100 # written to each drive's 0x1017
  consumer_heartbeat_ms: 50  # written to each drive's 0x1016 (the master's heartbeat)
  master_heartbeat_ms: 20    # how often the bridge sends its own heartbeat
  heartbeat_timeout_ms: 300  # a drive heartbeat older than this -> safe stop
  rpdo_loss_syncs: 10        # drive reaction after this many SYNCs without an RPDO
  abort_connection_option: 2 # 0x6007: 1 = fault, 2 = disable voltage, 3 = quick stop (all take the torque off)
  # PDO mapping (CiA 301 entries: index << 16 | sub << 8 | bits; docs/robot.md §3). At bring-up,
  # in pre-operational, `write` maps TPDO1/RPDO1 by SDO (COB-ID 0x1800/0x1400 with the PDO
  # disabled while mapped, transmission type 1 = every SYNC, entries in 0x1A00/0x1600) and reads
  # every object back; `check` writes nothing and only reads back. Any difference stops bring-up.
  pdo_mapping: write
  tpdo1_map: [0x60410010, 0x60640020, 0x60770010]  # statusword, position actual, torque actual (+ others, ignored)
  rpdo1_map: [0x60400010, 0x60710010]              # controlword, target torque
  # Commissioning (docs/robot.md §3): a DCF (CiA 306) per node, in `nodes`' order, or null. At
  # bring-up, in pre-operational, before the PDO mapping, every object of it with a
  # ParameterValue is written by SDO in the file's order and read back (a refusal or a
  # difference: exit 1). Checked before anything is sent (exit 2): the object in
  # configs/sr800-drive.eds, writable, its value of its type and in range, and the objects the
  # bridge writes itself (0x6060, 0x1006, 0x1016, 0x1017, 0x6007, 0x6072, the PDOs) only
  # with the value the bridge writes. `python -m drivers.dcfgen` writes that DCF.
  dcf: [null, null]

# Per-joint scaling. ASSUMPTIONS: no SR-800 datasheet was found; 2048-line encoders (x4),
# 50:1 gears, 40 / 20 N·m rated, 250 % max torque. Change them for your drives.
joints:
  - name: j1
    counts_per_rev: 8192
    gear_ratio: 50.0
    direction: 1
    zero_offset_counts: 0
    rated_torque_nm: 40.0
    max_torque_permille: 2500   # 0x6072, in 0.1 % of rated torque
    position_limit_rad: [-2.53, 2.53]
    speed_limit_rad_s: 3.0
  - name: j2
    counts_per_rev: 8192
    gear_ratio: 50.0
    direction: 1
    zero_offset_counts: 0
    rated_torque_nm: 20.0
    max_torque_permille: 2500
    position_limit_rad: [-2.53, 2.53]
    speed_limit_rad_s: 3.0

robot:
  l1_m: 0.45                 # link lengths: not in the paper; SR-800 is the 800 mm-reach model
  l2_m: 0.35
  elbow: 1                   # sign of q2 chosen by inverse kinematics

safety:
  torque_limit_nm: [100.0, 50.0]    # clamp, at most the drives' max torque
  torque_slew_nm_per_cycle: [5.0, 2.5]
  position_margin_rad: 0.0          # extra margin inside joints[].position_limit_rad
  absurd_speed_rad_s: 50.0          # start pose only: a jump faster than this is a bad reading
  # The glitch gate (drivers/encoder_gate.py): a sample further from where the joint can be
  # (last accepted q + speed·dt, ± ½ max_accel·dt² + encoder_gate_counts; and within the
  # speed limit) is rejected, counted, logged and treated as missing.
  max_accel_rad_s2: [200.0, 200.0]  # ~2-4x what the torque clamp can give the unloaded arm
  encoder_gate_counts: 30           # noise margin: 15 sigma of 2 counts RMS encoder noise
  # Trips on what the control does, checked every control cycle from the start of the approach
  # (not with --torque-off); windows in seconds, counted in cycles of loop.period_s. Worst seen
  # on the normal emulated scenarios, both controllers (README, "Safety trips"), in brackets.
  tracking_error_trip_rad: [0.02, 0.02]  # |q - q_ref| beyond this -> tracking_error; 20 mrad is
                                    # ≈ 10 mm at the tool [1.2 mrad]; .inf switches it off
  saturation_trip_s: 0.25           # the controller's torque at the same clamp (+ or -) this long
                                    # in a row -> torque_saturated: blocked or stalled arm
                                    # [never at the clamp; max 85 of 100 N·m]
  oscillation_torque_fraction: 0.5  # a reversal: the torque in force swings from >= +f·clamp to
                                    # <= -f·clamp or back (hysteresis), f in (0, 1]
  oscillation_reversals: 6          # this many reversals within oscillation_window_s -> oscillation
                                    # [2]; a 5 Hz bang-bang at the clamp makes 10 per second
  oscillation_window_s: 1.0

trajectory:
  kind: ellipse              # ellipse = eq. (60) as printed; eight = 2:1 Lissajous, same centre/amplitudes;
                             # pick_place; excitation (for `hil identify`)
  period_s: 10.0
  centre_m: [0.0, 0.55]
  amplitude_m: [0.30, 0.20]
  approach_s: 2.0            # smooth blend from the measured pose onto the trajectory
  pick_place:                # kind pick_place: pick -> place -> pick in one lap (period_s), straight
                             # minimum-jerk moves of (period_s - 2 dwell_s)/2 each; the lap starts at pick
    pick_m: [0.30, 0.45]     # where the part is picked up (x, y), m
    place_m: [-0.30, 0.45]   # where it is put down; the line between must be within reach
    dwell_s: 0.5             # standing still at each end
    grip_s: 0.15             # the plant grips / lets go this long after the arm arrives; < dwell_s
    max_speed_m_s: 1.0       # a period whose moves peak above this (1.875 D/T) is refused
    max_accel_m_s2: 2.0      # ... or above this (5.7735 D/T²)
    settle_tolerance_m: 5e-5 # settled: within this of the target (hil inspect's settling time)
  excitation:                # kind excitation: the identification run (`hil identify`, docs/robot.md): per joint a
                             # Fourier series of 1/period_s, coefficients chosen for a well-conditioned regressor
    harmonics: 5             # up to 5/period_s (0.5 Hz at 10 s)
    centre_rad: [0.9, 1.6]   # the middle of each joint's swing (near the ellipse's mid pose)
    amplitude_rad: [1.0, 0.8]      # each joint stays within centre ± amplitude
    max_speed_rad_s: [1.2, 1.5]
    max_accel_rad_s2: [4.0, 6.0]
    candidates: 64           # seeded random coefficient sets tried; the best-conditioned is kept
    seed: 1

# The arm the model-based controllers (dtsmnac, pid_ff, computed_torque) and PID's tuning
# rule assume (docs/controller.md, "The model"). Default: the paper's eq. (2) as printed, its
# non-symmetric row 2 included; `hil identify` writes a profile of the user's own arm (form base).
model:
  form: paper                # paper: eq. (2) as printed (row 2 from m21_kgm2); base: M21 = M12, C from M
  a1_kgm2: 1.7277            # M11 = a1 + 2 b cos q2
  a2_kgm2: 0.0918            # M12 = a2 + b cos q2
  a3_kgm2: 0.9184            # M22 = a3
  b_kgm2: 0.0954
  m21_kgm2: [0.3340, 0.3418] # form paper only: M21 = m21[0] + m21[1] cos q2, C21 = m21[1] sin q2 q̇1
  viscous_nms_rad: [31.8192, 12.5783]   # the printed C's constant diagonal
  coulomb_nm: [1.0256, 1.7842]

controller:
  kind: dtsmnac              # dtsmnac | pid | pid_ff | computed_torque (--controller sets it)
  pid:
    kp: [0.0, 0.0]           # 0 = derive from the nominal model (see controller/pid.py)
    ki: [0.0, 0.0]
    kd: [0.0, 0.0]
    bandwidth_hz: 0.0        # 0 = default of the tuning procedure
    derivative_filter_hz: 100.0
    recovery_band: [.inf, .inf]   # rad; the recovery governor (see dtsmnac below); off: PID rides jolts out
    recovery_limit: [5e-3, 5e-3]
    recovery_hz: 16.0
  pid_ff:                    # PID + nominal-model feedforward on the reference (controller/pid_ff.py)
    kp: [0.0, 0.0]           # N·m/rad; 0 = derive, PID's procedure (see controller/pid.py)
    ki: [0.0, 0.0]           # N·m/(rad·s)
    kd: [0.0, 0.0]           # N·m·s/rad
    bandwidth_hz: 0.0        # 0 = default of the tuning procedure (8.98 Hz)
    derivative_filter_hz: 100.0
    recovery_band: [.inf, .inf]   # rad; the recovery governor (see dtsmnac below); off: rides jolts out
    recovery_limit: [5e-3, 5e-3]
    recovery_hz: 16.0
  computed_torque:           # feedback linearisation on the nominal model (controller/computed_torque.py)
    kp: [0.0, 0.0]           # 1/s²; 0 = derive: 3ω²
    ki: [0.0, 0.0]           # 1/s³; 0 = derive: ω³
    kd: [0.0, 0.0]           # 1/s; 0 = derive: 3ω
    bandwidth_hz: 0.0        # ω/2π; 0 = PID's default (8.98 Hz)
    derivative_filter_hz: 100.0   # the filter of ė and of the q̇ in Ĉ(q, q̇) q̇ + f̂(q̇)
    recovery_band: [.inf, .inf]   # rad; the recovery governor (see dtsmnac below); off at these gains
    recovery_limit: [5e-3, 5e-3]
    recovery_hz: 16.0
  dtsmnac:                   # what each does: controller/dtsmnac.py, docs/controller.md
    lambda: [40.0, 40.0]            # 1/s: e decays like (1 − λT0)^k on the surface
    kd: [130.0, 130.0]              # 1/s: reaching law, S(k+1) − S(k) = −K_d T0 S(k) − …
    reaching_memory: [0.75, 0.75]   # μ: ΔS(k+1) = μ ΔS(k) − (1 − μ) K_d T0 S(k) − …; 0 = paper
    eta: [0.0, 0.0]                 # rad/s: η T0 sat(S/φ) of the reaching law
    delta: [0.0, 0.0]               # rad: robust term τ_Δ = −Δ sat(S/φ)
    phi: [1e-4, 1e-4]               # rad: boundary layer of sat(S/φ)
    neurons: 32                     # m of F̂ and Ĝ (paper: 5)
    neurons_delta: 5                # m of δ̂ (paper: 5)
    history: 1                      # n: S(k)…S(k−n+1) in υ
    sigma_f: null                   # widths (regressor units); null = PATH_OVERLAP × spacing
    sigma_g: null
    sigma_delta: 2.0
    centres_f: null                 # m × 4 lists; null = along the reference path
    centres_g: null
    centres_delta: null             # m × (2n + 6) lists; null = seeded uniform in [−1, 1]^d
    centres_on_path: true           # null centres_f/g: along the path; false = seeded uniform in [−1, 1]^4 (paper)
    regressor: reference            # ζ of F̂, Ĝ: reference = q_ref(k+2), q̇_ref; state = q̂(k+1), q̂̇ (paper: the state)
    seed: 1
    gamma_f: 1e-3                   # N·m per unit of the update signal c per cycle
    gamma_g: 5e-4                   # per unit of c·u per cycle (normalised); docs/controller.md §14
    gamma_delta: 0.0                # N·m per unit of S/s_scale per cycle
    leakage: 1e-5                   # σ-modification per cycle (time constant 100 s)
    bound_f: 20.0                   # ‖θ_F,i‖₂ ≤ bound_f (N·m)
    bound_g: 0.5                    # |g_i| ≤ bound_g < 1 (ball radius bound_g/√m)
    bound_delta: 10.0               # ‖θ_δ,i‖₂ ≤ bound_delta (N·m)
    s_scale: 1e-5                   # rad: S in υ and in the update laws
    velocity_scale: 0.5             # rad/s
    torque_scale: 20.0              # N·m
    accel_scale: 10.0               # rad/s²
    pairing_delay: 2                # cycles from a regressor to the S that measures it
    observer_hz: 40.0               # bandwidth of the α-β state filter on the encoder
    composite: 1.0                  # weight of the prediction error ν in the update signal
    s_weight: 0.0                   # weight of S in the update signal
    kappa: 0.05                     # robust update signal c/(1 + κ c²), c in s_scale units
    integral_clip: 1e-4             # rad: e is clipped to ±this in the surface's sum
    adapt: true                     # false = frozen weights (the nominal-model law)
    # The recovery governor (controller/governor.py): after a jolt (a payload picked up on the
    # move) the law tracks q_ref + d, d kept so that |q − q_ref − d| ≤ recovery_band, decaying
    # to 0 at recovery_hz (critically damped); .inf switches it off (the law as before).
    recovery_band: [4e-4, 3e-4]     # rad (~27, ~20 counts); wider ones measured to limit-cycle (docs/controller.md)
    recovery_limit: [5e-3, 5e-3]    # rad: the most d may hold; a stalled arm's law still reaches the clamp
    recovery_hz: 20.0               # Hz: how fast the governed reference returns to q_ref

# The emulator's true plant. The default scenario deliberately differs from the paper's
# nominal model (the uncertainty Δ of eq. (3)): a payload and mismatched friction.
plant:
  payload_kg: 1.0
  part_kg: 4.0               # pick_place: the part's mass, added to payload_kg while it is held;
                             # the plant grips and releases it by itself, the controller is not told
  scale:
    inertia: 1.0
    viscous: 1.15
    coulomb: 1.25
  stiction_ratio: 1.3        # breakaway torque / Coulomb torque
  substeps: 10               # integrator substeps per period
  q0_rad: [1.0, 1.0]         # pose at power-on
  hard_stop_rad: [2.62, 2.62]
  encoder_noise_counts: 0.0
  disturbance: []            # list of {joint, kind: pulse|sine, start_s, duration_s, amplitude_nm, freq_hz}
  payload_change: []         # list of {at_s, payload_kg}: a payload picked up mid-run

faults:
  seed: 1
  node: null                 # which node the faults hit; null = all
  drop_rate: 0.0
  delay_us: 0.0
  jitter_us: 0.0
  silence_at_s: null
  drive_fault_at_s: null
  bus_down_at_s: null        # the master's own interface goes down (sr800sim: send/recv raise ENETDOWN)
  malformed_rate: 0.0
  encoder_glitch_rate: 0.0
  error_frame_rate: 0.0

# The emulated drives' own PDO mapping at power-on, unlike the bridge's protocol.*_map (as a
# real drive's factory mapping is): a bridge that did not map them would read the wrong layout.
emulator:
  tpdo1_map: [0x60410010, 0x60770010, 0x60640020]  # statusword, torque actual, position actual
  rpdo1_map: [0x60710010, 0x60400010]              # target torque, controlword
  # Quirks of real drives (docs/robot.md, "Drive quirks"), all off by default:
  fixed_pdo_mapping: false     # true: the mapping above cannot be written (SDO abort 0x06010002)
  bootup_frame: true           # false: no boot-up frame after power-on or NMT reset, its heartbeat instead
  sdo_ignored_after_reset: 0   # SDO requests left unanswered after power-on and each NMT reset

log:
  dir: logs
  path: null                 # null = logs/<time>-<controller>.mcap (-2, -3, ... if a run of the same second has it)
  overwrite: false           # an existing log.path is refused; true replaces it (hil run --overwrite)
  chunk_size: 262144         # bytes; at most 262144
  compression: zstd
  weights_every: 10          # NN weights every N cycles
  joint_states_every: 10     # foxglove JointStates every N cycles
  raw_frames: true
  writer: process            # process | inline (lockstep only: the loop drains the rings itself)
  transforms_every: 20       # foxglove FrameTransforms base -> link1 -> link2 -> tool every N cycles
  paths_every: 100           # a segment of the reference and measured tool paths every N cycles
  time_origin: wall          # log time = wall-clock start of the run + robot time; zero: robot time

live:                        # hil run --live [HOST:]PORT: the run over the Foxglove WebSocket protocol
  port: null                 # null: no live view; 0: any free port (the line on stderr says which)
  host: 127.0.0.1            # local only; another address serves the network: the user's explicit choice
  rate_hz: 100.0             # the most messages per second per channel a client is sent
  queue_messages: 1024       # per client; a client that does not keep up loses the oldest (counted)
  max_clients: 16            # connected at once; one more is closed with 1013 and the reason
