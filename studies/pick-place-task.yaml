# The pick_place task (trajectory.kind: pick_place, configs/default.yaml's places and dwells):
# the arm fetches plant.part_kg from the pick place and leaves it at the place place, every lap,
# in the sensor conditions of studies/pick-place.yaml and with a heavier part. Every controller
# kind at its defaults; `python -m bench.robustness` runs it and writes the README's table.
base: {loop.duration_s: 32, trajectory.kind: pick_place}
scenarios:
  task-clean: {}
  task-noise-0.7: {plant.encoder_noise_counts: 0.7}
  task-drop-1: {faults.drop_rate: 0.01}
  task-noise-1-drop-0.5: {plant.encoder_noise_counts: 1, faults.drop_rate: 0.005}
  task-7kg-part: {plant.part_kg: 7}
grid:
  controller.kind: [pid, pid_ff, computed_torque, dtsmnac]
