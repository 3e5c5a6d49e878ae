"""Pure control math: DTSMNAC, PID, RBF nets, nominal model, kinematics, trajectories.

Each controller gets its own config section and a `ControlTask` (base.py); factory.py builds
the configured kind. Nothing here does I/O or imports hil/ or drivers/ (configs/ and numeric/
only): it runs alone in tests, replay and benchmarks.
"""
