"""A run on a bus: run.py assembles one (controller, reference, bus, logger, the joints'
hardware interface, the control loop) and closes it on every way out; loop.py is the cycle;
pacing.py, safety.py and rtsetup.py serve it; emulate.py and doctor.py are `hil emulate` and
`hil doctor`. Imports log/ (to write), never offline/."""
