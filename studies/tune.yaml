# hil tune studies/tune.yaml --out DIR: every controller kind, the same budget, then held out.
# Training: three 12 s scenarios (the last lap is [2, 12) s); held-out: eight 22 s scenarios
# none of the trials ran, the README's robustness rows (last lap [12, 22) s). docs/sweep.md.
base: {loop.duration_s: 12}
trials: 40                      # per controller, the start point included
batch: 4                        # trials asked at once: reproducible whatever the workers
seed: 0                         # TPE's, the same for every controller
metric: rms_cartesian_error_last_lap_m
penalty: 1.0e-3                 # m: what a run that trips scores (PID's worst finished run: 0.2 mm)
train:
  nominal: {}
  noise-1: {plant.encoder_noise_counts: 1, faults.seed: 1}
  heavy: {plant.payload_kg: 3, plant.scale.viscous: 1.3}
heldout:
  eight: {loop.duration_s: 22, trajectory.kind: eight}
  fast-laps: {loop.duration_s: 22, trajectory.period_s: 2.5}
  coulomb-2.5: {loop.duration_s: 22, plant.scale.coulomb: 2.5}
  pick-up: {loop.duration_s: 22, plant.payload_change: [{at_s: 12, payload_kg: 5}]}
  step-j2: {loop.duration_s: 22, plant.disturbance: [{joint: 2, kind: pulse, start_s: 15, duration_s: 1000,
                                                      amplitude_nm: 5}]}
  sine-0.137: {loop.duration_s: 22, plant.disturbance: [{joint: 1, kind: sine, start_s: 0, duration_s: 1000,
                                                         amplitude_nm: 8, freq_hz: 0.137}]}
  noise-2: {loop.duration_s: 22, plant.encoder_noise_counts: 2, faults.seed: 2}
  drop-1: {loop.duration_s: 22, faults.drop_rate: 0.01, faults.seed: 3}
controllers:
  pid:
    set: {controller.kind: pid}
    space:
      controller.pid.bandwidth_hz: {low: 3, high: 30, log: true}
      controller.pid.derivative_filter_hz: {low: 20, high: 400, log: true}
    start: {controller.pid.bandwidth_hz: 8.98, controller.pid.derivative_filter_hz: 100}
  pid_ff:
    set: {controller.kind: pid_ff}
    space:
      controller.pid_ff.bandwidth_hz: {low: 3, high: 30, log: true}
      controller.pid_ff.derivative_filter_hz: {low: 20, high: 400, log: true}
    start: {controller.pid_ff.bandwidth_hz: 8.98, controller.pid_ff.derivative_filter_hz: 100}
  computed_torque:
    set: {controller.kind: computed_torque}
    space:
      controller.computed_torque.bandwidth_hz: {low: 3, high: 30, log: true}
      controller.computed_torque.derivative_filter_hz: {low: 20, high: 400, log: true}
    start: {controller.computed_torque.bandwidth_hz: 8.98, controller.computed_torque.derivative_filter_hz: 100}
  dtsmnac:
    set: {controller.kind: dtsmnac}
    space:
      controller.dtsmnac.lambda: {low: 10, high: 160, log: true}
      controller.dtsmnac.kd: {low: 40, high: 400, log: true}
      controller.dtsmnac.reaching_memory: {low: 0, high: 0.95}
      controller.dtsmnac.observer_hz: {low: 15, high: 120, log: true}
      controller.dtsmnac.gamma_f: {low: 1.0e-4, high: 1.0e-2, log: true}
    start: {controller.dtsmnac.lambda: 40, controller.dtsmnac.kd: 130, controller.dtsmnac.reaching_memory: 0.75,
            controller.dtsmnac.observer_hz: 40, controller.dtsmnac.gamma_f: 1.0e-3}
