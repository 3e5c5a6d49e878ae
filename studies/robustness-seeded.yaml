# The README's robustness table, rows with a random fault or noise: each at faults.seed 1, 2, 3
# (the encoder noise draws from it too); the table shows the worst over the seeds.
base: {loop.duration_s: 22}   # the last lap is [12, 22) s, as in a 30 s run
scenarios:
  noise-0.5: {plant.encoder_noise_counts: 0.5}
  noise-1: {plant.encoder_noise_counts: 1}
  noise-2: {plant.encoder_noise_counts: 2}
  drop-0.1: {faults.drop_rate: 0.001}
  drop-1: {faults.drop_rate: 0.01}
  drop-2: {faults.drop_rate: 0.02}
  glitch-0.1: {faults.encoder_glitch_rate: 0.001}
  glitch-0.5: {faults.encoder_glitch_rate: 0.005}
grid:
  controller.kind: [pid, pid_ff, computed_torque, dtsmnac]
seeds: [1, 2, 3]
