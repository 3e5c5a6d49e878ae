# The README's robustness table, rows without a random fault: every controller kind at its
# defaults. `python -m bench.robustness` runs this, robustness-seeded.yaml and
# robustness-frozen.yaml with `hil sweep`, then writes the table (docs/sweep.md).
base: {loop.duration_s: 22}   # the last lap is [12, 22) s, as in a 30 s run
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
grid:
  controller.kind: [pid, pid_ff, computed_torque, dtsmnac]
