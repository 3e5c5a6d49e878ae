# Pick and place, held out (issue 26): ten events no other study or test uses, drawn once with
# Python's random.Random(26) -- a moment uniform in [12, 22) s, a payload uniform in 1.5-8 kg
# picked up (from 1 kg) or released (to 1 kg), encoder noise uniform in 0-1 count and 0-1 % of
# frames dropped -- on the ellipse and on the eight. No gain or key was chosen on these runs.
# As studies/pick-place.yaml: a 32 s run, the event in the lap [12, 22) s, the metric the lap
# after it [22, 32) s. `python -m bench.robustness` runs it; docs/controller.md, "Large signals".
base: {loop.duration_s: 32}
scenarios:
  pick-2.8kg-19.47s-noise-0.21-drop-0.6: {plant.payload_change: [{at_s: 19.47, payload_kg: 2.8}], plant.encoder_noise_counts: 0.21, faults.drop_rate: 0.006}
  release-6.5kg-19.76s-noise-0.04-drop-0.68: {plant.payload_kg: 6.5, plant.payload_change: [{at_s: 19.76, payload_kg: 1}], plant.encoder_noise_counts: 0.04, faults.drop_rate: 0.0068}
  release-7.7kg-18.35s-noise-0.99-drop-0.41: {plant.payload_kg: 7.7, plant.payload_change: [{at_s: 18.35, payload_kg: 1}], plant.encoder_noise_counts: 0.99, faults.drop_rate: 0.0041}
  pick-7.8kg-19.86s-noise-0.03-drop-0.94: {plant.payload_change: [{at_s: 19.86, payload_kg: 7.8}], plant.encoder_noise_counts: 0.03, faults.drop_rate: 0.0094}
  pick-5.4kg-13.29s-noise-0.84-drop-0.96: {plant.payload_change: [{at_s: 13.29, payload_kg: 5.4}], plant.encoder_noise_counts: 0.84, faults.drop_rate: 0.0096}
  release-1.7kg-20.28s-noise-0.97-drop-0.29: {plant.payload_kg: 1.7, plant.payload_change: [{at_s: 20.28, payload_kg: 1}], plant.encoder_noise_counts: 0.97, faults.drop_rate: 0.0029}
  release-1.8kg-13.24s-noise-0.01-drop-0.6: {plant.payload_kg: 1.8, plant.payload_change: [{at_s: 13.24, payload_kg: 1}], plant.encoder_noise_counts: 0.01, faults.drop_rate: 0.006}
  pick-7kg-20.16s-noise-0.42-drop-0.85: {plant.payload_change: [{at_s: 20.16, payload_kg: 7.0}], plant.encoder_noise_counts: 0.42, faults.drop_rate: 0.0085}
  pick-3.1kg-20.81s-noise-0.94-drop-0.38: {plant.payload_change: [{at_s: 20.81, payload_kg: 3.1}], plant.encoder_noise_counts: 0.94, faults.drop_rate: 0.0038}
  release-1.9kg-17.18s-noise-0.07-drop-0.54: {plant.payload_kg: 1.9, plant.payload_change: [{at_s: 17.18, payload_kg: 1}], plant.encoder_noise_counts: 0.07, faults.drop_rate: 0.0054}
grid:
  controller.kind: [pid_ff, computed_torque, dtsmnac]
  trajectory.kind: [ellipse, eight]
