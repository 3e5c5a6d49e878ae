"""The emulated SR-800: its two CiA 402 servo amplifiers and the arm's true dynamics.

One emulator, four faces, each named for what it is to its user:
- `emulator.Emulator`: the model itself, frames in and frames out, clocked by SYNC (tests and
  the faces below drive it);
- `bus.SR800SimBus`: the python-can interface `sr800sim` (entry point), a bus with the drives
  on its other side, in the same process (lockstep runs, the benchmarks);
- `serve.serve`: the drives as a node on any real python-can bus (vcan0, a second adapter);
- `hil emulate`: that node as a command (hil/runtime/emulate.py).
Behind the model: `drive` (one drive, its services a module each: `nmt`, `sdo` on the
dictionary `objects`, `heartbeat`, `emcy`, `pdo`, and `power`, its own CiA 402 state
machine), `plant` (the true arm, deliberately not the controller's nominal model) and
`faults` (seeded injection); `errors` is what the emulator refuses.
"""
