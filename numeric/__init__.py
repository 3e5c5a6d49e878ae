"""Shared plumbing of the pure packages (`controller`, `drivers`), below both: jit.py compiles
their per-cycle arithmetic, samples.py names what became of an encoder sample (the hardware
interface reports it, the controllers read it). No I/O, no project imports."""
