# Pick and place (issue 26): a payload picked up or released at ten moments spread over the
# lap [12, 22) s, on the ellipse and on the eight: 1 -> 3, 5 or 8 kg (cycled over the
# moments) and, at the same moments, 3, 5 or 8 -> 1 kg, each in one of the four sensor
# conditions (clean; 0.7 count of encoder noise; 1 % frames dropped; 1 count and 0.5 %
# dropped, also cycled). Every controller kind at its defaults. `python -m bench.robustness`
# runs it with `hil sweep` and writes the README's table; docs/controller.md, "Large signals".
# A 32 s run: the README's table gives the lap that holds the event [12, 22) s (the transient)
# and the lap after it [22, 32) s, the metric (has the error returned to its steady level?).
base: {loop.duration_s: 32}
scenarios:
  pick-3kg-12.37s-clean: {plant.payload_change: [{at_s: 12.37, payload_kg: 3}]}
  pick-5kg-13.34s-noise-0.7: {plant.payload_change: [{at_s: 13.34, payload_kg: 5}], plant.encoder_noise_counts: 0.7}
  pick-8kg-14.31s-drop-1: {plant.payload_change: [{at_s: 14.31, payload_kg: 8}], faults.drop_rate: 0.01}
  pick-3kg-15.28s-noise-1-drop-0.5: {plant.payload_change: [{at_s: 15.28, payload_kg: 3}], plant.encoder_noise_counts: 1, faults.drop_rate: 0.005}
  pick-5kg-16.25s-clean: {plant.payload_change: [{at_s: 16.25, payload_kg: 5}]}
  pick-8kg-17.22s-noise-0.7: {plant.payload_change: [{at_s: 17.22, payload_kg: 8}], plant.encoder_noise_counts: 0.7}
  pick-3kg-18.19s-drop-1: {plant.payload_change: [{at_s: 18.19, payload_kg: 3}], faults.drop_rate: 0.01}
  pick-5kg-19.16s-noise-1-drop-0.5: {plant.payload_change: [{at_s: 19.16, payload_kg: 5}], plant.encoder_noise_counts: 1, faults.drop_rate: 0.005}
  pick-8kg-20.13s-clean: {plant.payload_change: [{at_s: 20.13, payload_kg: 8}]}
  pick-3kg-21.10s-noise-0.7: {plant.payload_change: [{at_s: 21.1, payload_kg: 3}], plant.encoder_noise_counts: 0.7}
  release-5kg-12.37s-drop-1: {plant.payload_kg: 5, plant.payload_change: [{at_s: 12.37, payload_kg: 1}], faults.drop_rate: 0.01}
  release-8kg-13.34s-noise-1-drop-0.5: {plant.payload_kg: 8, plant.payload_change: [{at_s: 13.34, payload_kg: 1}], plant.encoder_noise_counts: 1, faults.drop_rate: 0.005}
  release-3kg-14.31s-clean: {plant.payload_kg: 3, plant.payload_change: [{at_s: 14.31, payload_kg: 1}]}
  release-5kg-15.28s-noise-0.7: {plant.payload_kg: 5, plant.payload_change: [{at_s: 15.28, payload_kg: 1}], plant.encoder_noise_counts: 0.7}
  release-8kg-16.25s-drop-1: {plant.payload_kg: 8, plant.payload_change: [{at_s: 16.25, payload_kg: 1}], faults.drop_rate: 0.01}
  release-3kg-17.22s-noise-1-drop-0.5: {plant.payload_kg: 3, plant.payload_change: [{at_s: 17.22, payload_kg: 1}], plant.encoder_noise_counts: 1, faults.drop_rate: 0.005}
  release-5kg-18.19s-clean: {plant.payload_kg: 5, plant.payload_change: [{at_s: 18.19, payload_kg: 1}]}
  release-8kg-19.16s-noise-0.7: {plant.payload_kg: 8, plant.payload_change: [{at_s: 19.16, payload_kg: 1}], plant.encoder_noise_counts: 0.7}
  release-3kg-20.13s-drop-1: {plant.payload_kg: 3, plant.payload_change: [{at_s: 20.13, payload_kg: 1}], faults.drop_rate: 0.01}
  release-5kg-21.10s-noise-1-drop-0.5: {plant.payload_kg: 5, plant.payload_change: [{at_s: 21.1, payload_kg: 1}], plant.encoder_noise_counts: 1, faults.drop_rate: 0.005}
grid:
  controller.kind: [pid, pid_ff, computed_torque, dtsmnac]
  trajectory.kind: [ellipse, eight]
