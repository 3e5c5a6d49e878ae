# The README's robustness table, the column of DTSMNAC with frozen weights (the nominal-model
# law): every row, each at faults.seed 1, 2, 3 (the rows without a random fault give the same
# run three times, which the table's command checks).
base: {loop.duration_s: 22, controller.kind: dtsmnac, controller.dtsmnac.adapt: false}
scenarios:
  default: {}
  coulomb-2.5: {plant.scale.coulomb: 2.5}
  sine-0.137: {plant.disturbance: [{joint: 1, kind: sine, start_s: 0, duration_s: 1000, amplitude_nm: 8,
                                    freq_hz: 0.137}]}
  step-j2: {plant.disturbance: [{joint: 2, kind: pulse, start_s: 15, duration_s: 1000, amplitude_nm: 5}]}
  payload-5: {plant.payload_change: [{at_s: 12, payload_kg: 5}]}
  period-2.5: {trajectory.period_s: 2.5}
  heavy: {plant.payload_kg: 3, plant.scale.viscous: 1.3}
  eight: {trajectory.kind: eight}
  sine-0.1: {plant.disturbance: [{joint: 1, kind: sine, start_s: 0, duration_s: 1000, amplitude_nm: 8,
                                  freq_hz: 0.1}]}
  noise-0.5: {plant.encoder_noise_counts: 0.5}
  noise-1: {plant.encoder_noise_counts: 1}
  noise-2: {plant.encoder_noise_counts: 2}
  drop-0.1: {faults.drop_rate: 0.001}
  drop-1: {faults.drop_rate: 0.01}
  drop-2: {faults.drop_rate: 0.02}
  glitch-0.1: {faults.encoder_glitch_rate: 0.001}
  glitch-0.5: {faults.encoder_glitch_rate: 0.005}
seeds: [1, 2, 3]
