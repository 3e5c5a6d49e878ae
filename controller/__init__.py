"""Pure control math: DTSMNAC, PID, RBF nets, nominal model, kinematics, trajectories.

Nothing here does I/O or imports hil/ or drivers/: it runs alone in tests, replay and
benchmarks.
"""
